/* Closed-loop driver of an exported controller header: reads cases from stdin, prints every tshc_step output
 * (and tshc_plan results) as C99 hex floats. Build with -DCARTPOLE for the cart-pole plant, else the bicycle.
 * stdin lines:  drive START[4] GOAL[4] MIRROR STEPS PARAM
 *               plan SETPOINT[4]                     (bicycle: goal, return value, task, certified, errors)   */
#include <stdio.h>
#include <string.h>
#include "controller.h"

#ifdef CARTPOLE
#define NC 1
static void plant(double z[4], const double a[NC], double prm)
{
    /* semantics §7 defaults, explicit Euler on the old values */
    double x = z[0], xd = z[1], th = z[2], thd = z[3], force = a[0];
    double g = 9.8, mc = 1.0, mp = 0.1, l = 0.5, muc = 0.0005, mup = 0.000002, ts = prm;
    double m = mc + mp, mpl = mp * l, sth = sin(th), cth = cos(th);
    double sgn = xd > 0.0 ? 1.0 : (xd < 0.0 ? -1.0 : 0.0);
    double thdd = (g * sth + cth * (-force - mpl * thd * thd * sth + muc * sgn) / m - mup * thd / mpl)
                  / (l * (4.0 / 3.0 - mp * cth * cth / m));
    double xdd = (force + mpl * (thd * thd * sth - thdd * cth) - muc * sgn) / m;
    z[0] = x + ts * xd;
    z[1] = xd + ts * xdd;
    z[2] = th + ts * thd;
    z[3] = thd + ts * thdd;
}
#else
#define NC 2
static void plant(double z[4], const double a[NC], double wheelbase)
{
    double x = z[0], y = z[1], psi = z[2];
    z[0] = x + TSHC_TS * a[0] * cos(psi);
    z[1] = y + TSHC_TS * a[0] * sin(psi);
    z[2] = psi + TSHC_TS / wheelbase * a[0] * (sin(a[1]) / cos(a[1]));
    z[3] = a[0];
}
#endif

int main(void)
{
    char what[16];
    while (scanf("%15s", what) == 1) {
        if (strcmp(what, "drive") == 0) {
            double z[4], goal[4], prm;
            int mirror, steps, t, k;
            tshc_memory m;
            if (scanf("%la %la %la %la %la %la %la %la %d %d %la", z, z + 1, z + 2, z + 3, goal, goal + 1,
                      goal + 2, goal + 3, &mirror, &steps, &prm) != 11)
                return 2;
            tshc_reset(&m, z, mirror);
            for (t = 0; t < steps; ++t) {
                double a[NC];
                tshc_step(&m, z, goal, a);
                for (k = 0; k < NC; ++k) printf(k ? " %a" : "%a", a[k]);
                printf("\n");
                plant(z, a, prm);
            }
            printf("end %a %a %a %a\n", z[0], z[1], z[2], z[3]);
#ifndef CARTPOLE
        } else if (strcmp(what, "plan") == 0) {
            double sp[4], goal[4] = {0.0, 0.0, 0.0, 0.0};
            tshc_plan_info info = {-2, -2, {0.0, 0.0, 0.0}};
            int r;
            if (scanf("%la %la %la %la", sp, sp + 1, sp + 2, sp + 3) != 4) return 2;
            r = tshc_plan(sp, NULL, goal, &info);
            printf("plan %d %a %a %a %a %d %d %a %a %a\n", r, goal[0], goal[1], goal[2], goal[3], info.task,
                   info.certified, info.error[0], info.error[1], info.error[2]);
#endif
        } else {
            return 2;
        }
    }
    return 0;
}
