/* mirrors proxsmc.controllers.psmc.psmc_law: Kikuuwe's PSMC, PID coupling, massless proxy,
 * backward Euler, closed form */
static double ${P}_psmc_law(double t, double q, double v, double qd, double qd_d,
                            double qd_dd, double fh, double bh, const ${P}_params *c,
                            ${P}_state *s, ${P}_signals *sig)
{
    double T = c->T;
    double kp = c->KP;
    double ki = c->KI;
    double kd = c->KD;
    double h = c->H;
    double P = s->p;
    double a_prev = s->a;
    double alpha = kp + ki * T + kd / T;
    double p0 = (kp * q + ki * T * q - ki * a_prev + kd * P / T + kd * v) / alpha;
    double pstar = (qd + h * qd_d + h * P / T) / (1.0 + h / T);
    double p, tau, pdot;
    (void)t;
    p = ${P}_implicit_sgn_solve(p0, pstar, alpha, c->F, &tau);
    pdot = (p - P) / T;
    s->p = p;
    s->p_dot = pdot;
    s->a = a_prev + T * (p - q);
    sig->p = p;
    sig->p_dot = pdot;
    sig->sigma_p = (qd - p) + h * (qd_d - pdot);
    sig->sigma_q = (qd - q) + h * (qd_d - v);
    sig->coupling = tau;
    if (c->output == 0.0) {
        return (tau + qd_dd - fh) / bh; /* acceleration command through the nominal model */
    }
    return c->u0 + tau; /* force-input plant */
}
