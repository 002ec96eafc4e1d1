/* mirrors proxsmc.plants.pma.pma_fb: eq. (26), f = (F0 - M g - B0 x' - K0 x)/M,
 * b = (F1 - B1 x' - K1 x)/M; mode 1 (x' >= 0, inflating) uses B0i, B1i, mode 0 B0d, B1d */
static void ${P}_model_fb(const ${P}_model *mp, double q, double v, double t, int mode,
                          double *f, double *b)
{
    double m = mp->mass;
    double b0, b1;
    (void)t;
    if (mode == 1) {
        b0 = mp->B0i;
        b1 = mp->B1i;
    } else {
        b0 = mp->B0d;
        b1 = mp->B1d;
    }
    *f = (mp->F0 - m * mp->g - b0 * v - mp->K0 * q) / m;
    *b = (mp->F1 - b1 * v - mp->K1 * q) / m;
}

/* mirrors proxsmc.engine.plants.plant_switch for the PMA: the sign of the velocity */
static double ${P}_model_switch(const ${P}_model *mp, double q, double v)
{
    (void)mp;
    (void)q;
    return v;
}
