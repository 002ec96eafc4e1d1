/* mirrors proxsmc.controllers.stsmc.sta_implicit_solve: the unique y of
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

/* mirrors proxsmc.controllers.stsmc.stsmc_law: super-twisting SMC on sigma_q of eq. (3),
 * implicit (closed form, with the perturbation estimate p_hat = s->a and the predicted next
 * sigma_q = s->p_dot) or explicit, anti-windup of w */
static double ${P}_stsmc_law(double t, double q, double v, double qd, double qd_d,
                             double qd_dd, double fh, double bh, const ${P}_params *c,
                             ${P}_state *s, ${P}_signals *sig)
{
    double T = c->T;
    double h = c->H;
    double k1 = c->k1;
    double k2 = c->k2;
    int implicit = c->discretization != 0.0;
    double sq = qd_d - v + h * (qd - q);
    double w = s->w;
    double ph = s->a;
    double w_new, sw, root, nominal, u;
    if (implicit) {
        double g, y;
        if (fabs(t - s->t_prev - T) <= 0.5 * T) {
            double inno = (sq - s->p_dot) / T; /* p - p_hat over the last period */
            if (c->p_cutoff > 0.0) {
                ph = ph - expm1(-2.0 * ${P}_PI * c->p_cutoff * T) * inno;
            } else {
                ph = ph + inno;
            }
        }
        y = ${P}_sta_implicit_solve(sq + T * (ph - w), T * k1, T * T * k2, &g);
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
            if (implicit) {
                sw = sw - (w_new - w);
            }
            w_new = w;
            u = (nominal + sw) / bh;
        }
    }
    if (implicit) {
        /* the sigma_q of the next sample this command predicts, after the output limits */
        double sw_out = sw;
        if (u > c->u_max) {
            sw_out = bh * c->u_max - nominal;
        } else if (u < c->u_min) {
            sw_out = bh * c->u_min - nominal;
        }
        s->a = ph;
        s->p_dot = sq + T * (ph - sw_out);
    }
    s->w = w_new;
    sig->sigma_q = sq;
    sig->w = w_new;
    return u;
}
