/* mirrors proxsmc.controllers.epsmc.epsmc_law: extended model-based PSMC, eq. (2)-(7),
 * backward Euler, exact closed form */
static double ${P}_epsmc_law(double t, double q, double v, double qd, double qd_d,
                             double qd_dd, double fh, double bh, const ${P}_params *c,
                             ${P}_state *s, ${P}_signals *sig)
{
    double T = c->T;
    double kp = c->KP;
    double kd = c->KD;
    double h = c->H;
    double gam = c->Gamma;
    double mp = c->m_p;
    double P = s->p;
    double p, pdot, coupling;
    (void)t;
    if (mp == 0.0) {
        /* eq. (7), m_p = 0 */
        double alpha = kp + kd / T;
        double p0 = (kp * q + kd * P / T + kd * v) / alpha;
        double pstar = (qd_d + P / T + h * qd) / (1.0 / T + h);
        p = ${P}_implicit_sgn_solve(p0, pstar, alpha, gam, &coupling);
        pdot = (p - P) / T;
    } else {
        /* eq. (7) with m_p > 0: backward Euler on p' and p, unknown w = p'_k */
        double W = s->p_dot;
        double a = mp / T + mp * h + kp * T + kd;
        double w0 = (mp * W / T - kp * (P - q) + kd * v + mp * qd_dd + mp * h * qd_d) / a;
        double wstar = (qd_d + h * (qd - P)) / (1.0 + h * T);
        double unused;
        pdot = ${P}_implicit_sgn_solve(w0, wstar, a, gam, &unused);
        p = P + T * pdot;
        coupling = kp * (p - q) + kd * (pdot - v);
    }
    s->p = p;
    s->p_dot = pdot;
    sig->p = p;
    sig->p_dot = pdot;
    sig->sigma_p = qd_d - pdot + h * (qd - p); /* eq. (2) */
    sig->sigma_q = qd_d - v + h * (qd - q);    /* eq. (3) */
    sig->coupling = coupling;
    return (coupling - fh - h * v + h * qd_d + qd_dd) / bh; /* eq. (6) */
}
