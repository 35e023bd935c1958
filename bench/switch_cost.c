/* bench/switch_cost.c - what a skill switch of dsm_node costs (node_rep_activate with the handover: the model
 * copied, the controller initialised on it, the motion handed over) against one controller tick, on a blob of
 * each of two skills of one robot. Not part of the build; with the host build made:
 *
 *   R=$PWD; SP=$R/.venv/lib/python3.11/site-packages
 *   cc -O2 -std=c11 -DDSM_MAX_COMPONENTS=16 -DDSM_MAX_JOINTS=16 -DDSM_MAX_EFFECTORS=2 -I$R/firmware/include \
 *      -I$R/firmware/desktop -I$R/build/host/lcm_types/gen/c -I$SP/include bench/switch_cost.c \
 *      firmware/desktop/node_repertoire.c build/host/firmware/libdsm.a build/host/lcm_types/libdsm_lcmtypes_c.a \
 *      -L$SP/lib -llcm -Wl,-rpath,$SP/lib -lpthread -lm -o /tmp/switch_cost
 *   /tmp/switch_cost grasp.bin lift.bin
 *
 * Prints the mean wall time of each over 2000 alternations (switching back and forth between the skills). */
#define _POSIX_C_SOURCE 200809L
#include <stdio.h>
#include <stdlib.h>
#include <time.h>
#include "node_repertoire.h"
static double now(void)
{
    struct timespec t;
    clock_gettime(CLOCK_MONOTONIC, &t);
    return t.tv_sec + 1e-9 * t.tv_nsec;
}
static dsm_model work;
static dsm_controller ctrl;
int main(int argc, char **argv)
{
    if (argc < 3) return 2;
    static uint8_t buf[1 << 20];
    FILE *f = fopen(argv[1], "rb");
    size_t n = fread(buf, 1, sizeof buf, f);
    fclose(f);
    if (dsm_model_load(&work, buf, n) != DSM_OK) return 1;
    dsm_controller_config cfg;
    if (dsm_controller_config_default(&work, &cfg) != DSM_OK) return 1;
    char opt[4096];
    snprintf(opt, sizeof opt, "b=%s", argv[2]);
    if (node_rep_option_skill(opt) != 0) return 1;
    node_rep_overrides ov = {-1.0, -1, 1};
    if (node_rep_load(&work, &cfg, &ov, 1) != 0) return 1;
    if (dsm_controller_init(&ctrl, &work, &cfg) != DSM_OK) return 1;
    dsm_real th[DSM_MAX_JOINTS], cmd[DSM_MAX_JOINTS], d[DSM_MAX_JOINTS], g0;
    for (int i = 0; i < work.n; ++i) th[i] = work.start[work.m + i];
    const int N = 2000;
    double ts = 0, tw = 0;
    double t0;
    for (int k = 0; k < N; ++k) {
        t0 = now();
        if (dsm_controller_step(&ctrl, th, cmd, d) != DSM_OK) return 1;
        ts += now() - t0;
        for (int i = 0; i < work.n; ++i) th[i] = cmd[i];
        t0 = now();
        if (node_rep_activate(k % 2 ? 0 : 1, &work, &ctrl, 1, &g0) != DSM_OK) return 1;
        tw += now() - t0;
    }
    printf("controller tick %.2f us, skill switch (model copy + init + handover) %.2f us, sizeof(dsm_model) %zu B, "
           "sizeof(dsm_controller) %zu B\n",
           1e6 * ts / N, 1e6 * tw / N, sizeof(dsm_model), sizeof(dsm_controller));
    return 0;
}
