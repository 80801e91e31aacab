/* A task's closed loop on the kinematic bicycle: the exported controller (controller.h, double or float: its
 * tshc_real) against the plant in double (explicit Euler, as tshc.plants.bicycle.step), with the goal test of
 * eq. (1) in double on the state after each step (t_goal consecutive hits: solved).
 * stdin lines:  loop START[4] GOAL[4] TOL[3] T_GOAL T_MAX MIRROR WHEELBASE TS   (numbers as C99 hex floats)
 * stdout lines: solved steps x y psi v                                         (the final state as hex floats)
 * With MIRROR 1 the episode is served by control mirroring: start and goal are given in the real frame. */
#include <math.h>
#include <stdio.h>
#include <string.h>
#include "controller.h"

#define PI 3.141592653589793
static double wrap(double a) { return a - 2.0 * PI * floor((a + PI) / (2.0 * PI)); }

int main(void)
{
    char what[16];
    while (scanf("%15s", what) == 1) {
        double z[4], goal[4], tol[3], wb, ts;
        int t_goal, t_max, mirror, t, k, run = 0, solved = 0, steps = 0;
        tshc_real zr[4], gr[4], ar[2];
        tshc_memory m;
        if (strcmp(what, "loop") != 0) return 2;
        if (scanf("%la %la %la %la %la %la %la %la %la %la %la %d %d %d %la %la", z, z + 1, z + 2, z + 3, goal,
                  goal + 1, goal + 2, goal + 3, tol, tol + 1, tol + 2, &t_goal, &t_max, &mirror, &wb, &ts) != 16)
            return 2;
        for (k = 0; k < 4; ++k) {
            zr[k] = (tshc_real)z[k];
            gr[k] = (tshc_real)goal[k];
        }
        tshc_reset(&m, zr, mirror);
        for (t = 0; t < t_max; ++t) {
            double x = z[0], y = z[1], psi = z[2], v, delta;
            for (k = 0; k < 4; ++k) zr[k] = (tshc_real)z[k];
            tshc_step(&m, zr, gr, ar);
            v = (double)ar[0];
            delta = (double)ar[1];
            z[0] = x + ts * v * cos(psi);
            z[1] = y + ts * v * sin(psi);
            z[2] = psi + ts / wb * v * (sin(delta) / cos(delta));
            z[3] = v;
            steps = t + 1;
            if (!(isfinite(z[0]) && isfinite(z[1]) && isfinite(z[2]) && isfinite(z[3]))) break;
            run = (sqrt((z[0] - goal[0]) * (z[0] - goal[0]) + (z[1] - goal[1]) * (z[1] - goal[1])) <= tol[0] && fabs(wrap(z[2] - goal[2])) <= tol[1]
                   && fabs(z[3] - goal[3]) <= tol[2])
                      ? run + 1
                      : 0;
            if (run >= t_goal) {
                solved = 1;
                break;
            }
        }
        printf("%d %d %a %a %a %a\n", solved, steps, z[0], z[1], z[2], z[3]);
    }
    return 0;
}
