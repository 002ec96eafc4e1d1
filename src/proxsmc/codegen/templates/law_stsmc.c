/* mirrors proxsmc.laws.controllers.sta_implicit_solve: the unique y of
 * y + a |y|^(1/2) sgn(y) + c Sgn(y) contains xi (a, c >= 0); *g = the selection of Sgn(y) */
static double ${P}_sta_implicit_solve(double xi, double a, double c, double *g)
{
    double m = fabs(xi);
    double d, r;
    if (m <= c) {
        *g = c > 0.0 ? xi / c : 0.0;
        return 0.0;
    }
    *g = xi > 0.0 ? 1.0 : -1.0;
    d = m - c;
    r = 2.0 * d / (a + sqrt(a * a + 4.0 * d));
    return *g * r * r;
}

/* mirrors proxsmc.laws.controllers.stsmc_law: super-twisting SMC on sigma_q of eq. (3),
 * implicit (closed form) or explicit, anti-windup of w */
static double ${P}_stsmc_law(double t, double q, double v, double qd, double qd_d,
                             double qd_dd, double fh, double bh, const ${P}_params *c,
                             ${P}_state *s, ${P}_signals *sig)
{
    double T = c->T;
    double h = c->H;
    double k1 = c->k1;
    double k2 = c->k2;
    double sq = qd_d - v + h * (qd - q);
    double w = s->w;
    double w_new, sw, root, nominal, u;
    (void)t;
    if (c->discretization != 0.0) {
        double g;
        double y = ${P}_sta_implicit_solve(sq - T * w, T * k1, T * T * k2, &g);
        w_new = w + T * k2 * g;
        root = k1 * sqrt(fabs(y));
        sw = (y > 0.0 ? root : (y < 0.0 ? -root : 0.0)) + w_new;
    } else {
        double sgn = sq > 0.0 ? 1.0 : (sq < 0.0 ? -1.0 : 0.0);
        root = k1 * sqrt(fabs(sq));
        sw = root * sgn + w;
        w_new = w + T * k2 * sgn;
    }
    nominal = qd_dd - fh + h * (qd_d - v);
    u = (nominal + sw) / bh;
    if (c->anti_windup != 0.0) {
        double push = (w_new - w) * (bh > 0.0 ? 1.0 : -1.0); /* > 0: the new w raises u */
        if ((u > c->u_max && push > 0.0) || (u < c->u_min && push < 0.0)) {
            if (c->discretization != 0.0) {
                sw = sw - (w_new - w);
            }
            w_new = w;
            u = (nominal + sw) / bh;
        }
    }
    s->w = w_new;
    sig->sigma_q = sq;
    sig->w = w_new;
    return u;
}
