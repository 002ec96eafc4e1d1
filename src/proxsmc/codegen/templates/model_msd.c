/* mirrors proxsmc.plants.msd.msd_fb: q'' = (-k q - c q' + u)/m */
static void ${P}_model_fb(const ${P}_model *mp, double q, double v, double t, int mode,
                          double *f, double *b)
{
    double m = mp->m;
    (void)t;
    (void)mode;
    *f = (-mp->k * q - mp->c * v) / m;
    *b = 1.0 / m;
}

/* mirrors proxsmc.engine.plants.plant_switch: one mode */
static double ${P}_model_switch(const ${P}_model *mp, double q, double v)
{
    (void)mp;
    (void)q;
    (void)v;
    return 1.0;
}
