/* mirrors proxsmc.engine.controllers.implicit_sgn_solve: the unique x of
 * alpha (x - x0) in bound * Sgn(xstar - x), alpha > 0; *force = alpha (x - x0) */
static double ${P}_implicit_sgn_solve(double x0, double xstar, double alpha, double bound,
                                      double *force)
{
    double d = xstar - x0;
    double lim = bound / alpha;
    double f;
    if (d > lim) {
        *force = bound;
        return x0 + lim;
    }
    if (d < -lim) {
        *force = -bound;
        return x0 - lim;
    }
    f = alpha * d;
    *force = ${P}_min(${P}_max(f, -bound), bound);
    return xstar;
}
