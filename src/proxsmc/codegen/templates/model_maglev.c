/* mirrors proxsmc.plants.maglev.maglev_fb: q'' = g - (k/m) u / q^2, u = i^2 */
static void ${P}_model_fb(const ${P}_model *mp, double q, double v, double t, int mode,
                          double *f, double *b)
{
    (void)v;
    (void)t;
    (void)mode;
    *f = mp->g;
    *b = -mp->k / (mp->m * q * q);
}

/* mirrors proxsmc.engine.plants.plant_switch: one mode */
static double ${P}_model_switch(const ${P}_model *mp, double q, double v)
{
    (void)mp;
    (void)q;
    (void)v;
    return 1.0;
}
