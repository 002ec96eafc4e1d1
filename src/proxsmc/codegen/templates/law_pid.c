/* mirrors proxsmc.controllers.pid.pid_law: discrete PID (direction b_sign), D on measured velocity,
 * conditional-integration anti-windup */
static double ${P}_pid_law(double t, double q, double v, double qd, double qd_d, double qd_dd,
                           const ${P}_params *c, ${P}_state *s, ${P}_signals *sig)
{
    double T = c->T;
    double sgn = c->b_sign;
    double e = qd - q;
    double de = qd_d - v;
    double a_new = s->a + T * e;
    double u = c->u0 + sgn * (c->KP * e + c->KI * a_new + c->KD * de);
    double push = sgn * e; /* > 0: integrating raises u */
    (void)t;
    (void)qd_dd;
    (void)sig;
    if (c->anti_windup != 0.0 && ((u > c->u_max && push > 0.0) || (u < c->u_min && push < 0.0))) {
        /* integrating would wind further into the limit: hold the integral */
        u = c->u0 + sgn * (c->KP * e + c->KI * s->a + c->KD * de);
    } else {
        s->a = a_new;
    }
    return u;
}
