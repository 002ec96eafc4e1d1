/* mirrors proxsmc.controllers.smc.smc_law: model-based SMC; boundary != 0 uses
 * sat(sigma_q / phi) instead of sgn(sigma_q) */
static double ${P}_smc_law(double t, double q, double v, double qd, double qd_d, double qd_dd,
                           double fh, double bh, const ${P}_params *c, ${P}_state *s,
                           ${P}_signals *sig, int boundary)
{
    double h = c->H;
    double sq = qd_d - v + h * (qd - q);
    double sw;
    (void)t;
    (void)s;
    if (boundary) {
        sw = ${P}_min(${P}_max(sq / c->phi, -1.0), 1.0);
    } else {
        sw = sq > 0.0 ? 1.0 : (sq < 0.0 ? -1.0 : 0.0);
    }
    sig->sigma_q = sq;
    return (qd_dd - fh + h * (qd_d - v) + c->Gamma * sw) / bh;
}
