/* mirrors proxsmc.plants.pendulum.pendulum_fb: q'' = -(g/l) sin q - c q' + u/(m l^2) */
static void ${P}_model_fb(const ${P}_model *mp, double q, double v, double t, int mode,
                          double *f, double *b)
{
    double ell = mp->l;
    (void)t;
    (void)mode;
    *f = -(mp->g / ell) * sin(q) - mp->c * v;
    *b = 1.0 / (mp->m * ell * ell);
}

/* mirrors proxsmc.engine.plants.plant_switch: one mode */
static double ${P}_model_switch(const ${P}_model *mp, double q, double v)
{
    (void)mp;
    (void)q;
    (void)v;
    return 1.0;
}
