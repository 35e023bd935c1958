/* autonomous_tick.c - the autonomous tick's steps 1-6a (dsm_field_step) and the step bound in closed loop with
 * the ideal plant, for a callgrind count (bench/autonomous_tick.py builds it and the two blobs it reads).
 *   autonomous_tick MODEL_V2.bin FIELD_V3.bin REPS TICKS: REPS movements of TICKS ticks from the mean start
 *   towards the mean end moved 1 cm in x; prints the final joint 0 and the sum of the guard's lambda. */
#include <stdio.h>
#include <stdlib.h>
#include "dsm/dsm_field.h"
#include "dsm/dsm_kinematics.h"
#include "dsm/dsm_model.h"
static dsm_model md;
static dsm_field fl;
static unsigned char b2[1 << 16], b3[1 << 16];
static size_t rd(const char *p, unsigned char *b)
{
    FILE *f = fopen(p, "rb");
    if (f == NULL) {
        return 0;
    }
    size_t n = fread(b, 1, 1 << 16, f);
    fclose(f);
    return n;
}
int main(int argc, char **argv)
{
    if (argc != 5) {
        return 2;
    }
    int reps = atoi(argv[3]), ticks = atoi(argv[4]);
    size_t n2 = rd(argv[1], b2), n3 = rd(argv[2], b3);
    if (dsm_model_load(&md, b2, n2) != DSM_OK || dsm_field_load(&fl, b3, n3) != DSM_OK) return 3;
    double g2[8], th[5], xd[22], w[22], dth[16], lam, acc = 0;
    for (int i = 0; i < 8; ++i) g2[i] = md.end[i];
    g2[0] += 0.01;  /* moved goal in x only: the joint goal as demonstrated (IK not run here) */
    for (int r = 0; r < reps; ++r) {
        for (int i = 0; i < 5; ++i) th[i] = md.start[3 + i];
        for (int k = 0; k < ticks; ++k) {
            if (dsm_field_step(&fl, &md, th, g2, xd, w, dth, &lam) != DSM_OK) return 1;
            for (int i = 0; i < 5; ++i) {
                double v = md.vmax[i] * md.tick, s = dth[i] > v ? v : (dth[i] < -v ? -v : dth[i]);
                th[i] += s;
            }
            acc += lam;
        }
    }
    printf("%.17g %.17g\n", th[0], acc);
    return 0;
}
