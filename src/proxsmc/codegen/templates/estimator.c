/* mirrors proxsmc.engine.controllers.adapt_sliding: the sliding variable of the RBF adaptation */
static double ${P}_adapt_sliding(double q, double v, double qd, double qd_d, const ${P}_params *c)
{
${adapt_sliding_body}
}

/* mirrors proxsmc.estimators.tde.tde_estimate: a_hat_{k-1} - b_bar u_{k-1}, low-pass */
static double ${P}_tde_estimate(double t, double v, double fh, double bb,
                                const ${P}_params *c, ${P}_state *s)
{
    double T = c->T;
    double held = s->f_est;
    double raw = (v - s->v_prev) / T - bb * s->u_last;
    double f;
    if (!(fabs(t - s->t_prev - T) <= 0.5 * T)) {
        raw = NAN;
    }
    if (!isfinite(raw)) {
        f = isfinite(held) ? held : fh;
    } else if (c->tde_cutoff > 0.0 && isfinite(held)) {
        f = held - expm1(-2.0 * ${P}_PI * c->tde_cutoff * T) * (raw - held);
    } else {
        f = raw;
    }
    return f;
}

/* mirrors proxsmc.estimators.rbf.rbf_basis: Gaussian (i, j) of the centre grid */
static double ${P}_rbf_basis(int i, int j, double q, double v, const ${P}_params *c)
{
    int nq = (int)c->rbf_nq;
    int nv = (int)c->rbf_nv;
    double span_q = c->rbf_q_max - c->rbf_q_min;
    double span_v = 2.0 * c->rbf_v_max;
    double wq, cq, wv, cv, dq, dv;
    if (nq > 1) {
        wq = c->rbf_width * span_q / (double)(nq - 1);
        cq = c->rbf_q_min + (double)i * span_q / (double)(nq - 1);
    } else {
        wq = c->rbf_width * span_q;
        cq = c->rbf_q_min + 0.5 * span_q;
    }
    if (nv > 1) {
        wv = c->rbf_width * span_v / (double)(nv - 1);
        cv = -c->rbf_v_max + (double)j * span_v / (double)(nv - 1);
    } else {
        wv = c->rbf_width * span_v;
        cv = 0.0;
    }
    dq = (q - cq) / wq;
    dv = (v - cv) / wv;
    return exp(-0.5 * (dq * dq + dv * dv));
}

/* mirrors proxsmc.estimators.rbf.rbf_estimate: explicit Euler step of W' = -Gamma_w phi sigma,
 * projection onto ||W|| <= rbf_w_max, f_hat = [f_model +] W' phi */
static double ${P}_rbf_estimate(double q, double v, double qd, double qd_d, double fh,
                                const ${P}_params *c, ${P}_state *s, ${P}_signals *sig)
{
    double T = c->T;
    int nq = (int)c->rbf_nq;
    int nv = (int)c->rbf_nv;
    double inc = -T * c->rbf_gain * ${P}_adapt_sliding(q, v, qd, qd_d, c);
    double dot = 0.0, n2 = 0.0, norm;
    int i, j, k;
    if (!isfinite(inc)) {
        inc = 0.0;
    }
    for (i = 0; i < nq; i++) {
        for (j = 0; j < nv; j++) {
            double phi = ${P}_rbf_basis(i, j, q, v, c);
            double wk;
            k = i * nv + j;
            wk = s->rbf_w[k] + inc * phi;
            s->rbf_w[k] = wk;
            dot += wk * phi;
            n2 += wk * wk;
        }
    }
    norm = sqrt(n2);
    if (norm > c->rbf_w_max) {
        double scale = c->rbf_w_max / norm;
        for (k = 0; k < nq * nv; k++) {
            s->rbf_w[k] = s->rbf_w[k] * scale;
        }
        dot = dot * scale;
        norm = c->rbf_w_max;
    }
    sig->w_norm = norm;
    return c->rbf_prior != 0.0 ? fh + dot : dot;
}

/* mirrors proxsmc.engine.controllers.estimate: (f_hat + d_hat, b_bar) of the estimator */
static double ${P}_estimate(double t, double q, double v, double qd, double qd_d, double fh,
                            double *bh, const ${P}_params *c, ${P}_state *s,
                            ${P}_signals *sig)
{
    double bb = c->b_bar;
    if (isnan(bb)) {
        bb = *bh;
    }
    *bh = bb;
    if (c->estimator == ${EST_TDE}) {
        return ${P}_tde_estimate(t, v, fh, bb, c, s);
    }
    if (c->estimator == ${EST_RBF}) {
        return ${P}_rbf_estimate(q, v, qd, qd_d, fh, c, s, sig);
    }
    return NAN;
}
