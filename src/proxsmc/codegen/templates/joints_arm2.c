/* mirrors proxsmc.plants.arm2.arm2_torque_law (proxsmc.plants.arm2: arm2_mass, arm2_bias):
 * u = M(q) a + C(q, q') q' + g(q) + F_v q' of the two-link arm */
static void ${P}_model_torque(const ${P}_robot_model *p, const double *q, const double *v,
                              const double *a, double *u)
{
    double m2 = p->m2;
    double l1 = p->l1;
    double lc1 = p->lc1;
    double lc2 = p->lc2;
    double c2 = cos(q[1]);
    double m22 = m2 * lc2 * lc2 + p->I2;
    double m12 = m2 * (lc2 * lc2 + l1 * lc2 * c2) + p->I2;
    double m11 = (p->m1 * lc1 * lc1 + m2 * (l1 * l1 + lc2 * lc2 + 2.0 * l1 * lc2 * c2)
                  + p->I1 + p->I2);
    double h = -p->m2 * p->l1 * p->lc2 * sin(q[1]);
    double c11 = h * v[1], c12 = h * (v[0] + v[1]), c21 = -h * v[0], c22 = 0.0;
    double g = p->g;
    double c12q = cos(q[0] + q[1]);
    double g2 = p->m2 * p->lc2 * g * c12q;
    double g1 = (p->m1 * p->lc1 + p->m2 * p->l1) * g * cos(q[0]) + g2;
    double n1 = c11 * v[0] + c12 * v[1] + g1 + p->fv1 * v[0];
    double n2 = c21 * v[0] + c22 * v[1] + g2 + p->fv2 * v[1];
    u[0] = m11 * a[0] + m12 * a[1] + n1;
    u[1] = m12 * a[0] + m22 * a[1] + n2;
}
