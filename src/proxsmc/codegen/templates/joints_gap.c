/* mirrors proxsmc.engine.controllers.${law}_gap: the implicit step of the joint's law as
 * alpha (x - x0) in bound Sgn(xstar - x); and proxsmc.engine.joints.ball_bounds: the
 * bound of each joint's step under one isotropic bound ||f_c|| <= Gamma */
static void ${P}_gap(const ${J}_controller *c, double q, double v, double qd, double qd_d,
                     double qd_dd, double *x0, double *xstar, double *alpha)
{
${gap_body}
}

static void ${P}_ball_bounds(const ${P}_robot *r, const double *q, const double *qdot,
                             const double *qd, const double *qd_dot, const double *qd_ddot,
                             double *bound)
{
    double gam = r->joint[0].par.${bound_field};
    double n2 = 0.0, alpha = 1.0, norm;
    double d[${P}_N];
    int i;
    for (i = 0; i < ${P}_N; i++) {
        double x0, xstar;
        bound[i] = gam;
        ${P}_gap(&r->joint[i], q[i], qdot[i], qd[i], qd_dot[i], qd_ddot[i], &x0, &xstar,
                 &alpha);
        d[i] = xstar - x0;
        n2 += d[i] * d[i];
    }
    if (!isfinite(n2)) {
        return;
    }
    norm = sqrt(n2);
    if (alpha * norm <= gam) {
        return;
    }
    for (i = 0; i < ${P}_N; i++) {
        bound[i] = gam * (fabs(d[i]) / norm);
    }
}
