/* main.c - the board image: runs the compiled-in model (dsm_params.h, from `dsmod export --header`) for a
 * whole reproduction against the ideal plant (θ*_{k+1} = θ_cmd,k) and reports it over semihosting in a
 * compact form: the float bits of every command as hex, one line per tick.
 *
 *   DSM-BOARD v1 n=<n> m=<m> T=<T> ticks=<N> goal_status=<s>
 *   GOAL <d hex words>          the goal g2 used ([x; θ])
 *   <k> <n hex words>           θ_cmd of tick k, k = 0..N-1
 *   DSM-END errors=<e> status=<last status>
 *
 * Exit code 0 if the model loaded and every tick succeeded, else the failing dsm_status (1..14). The goal
 * is the demonstrated end moved by (DSM_BOARD_GOAL_DX, _DY, _DZ) metres for the first end-effector (or the
 * demonstrated end for joint-only models). No heap, no stdio: output goes through write(). */
#include <string.h>
#include <unistd.h>

#include "dsm/dsm.h"
#include "dsm_params.h"

#ifndef DSM_BOARD_GOAL_DX
#define DSM_BOARD_GOAL_DX 0.02f
#endif
#ifndef DSM_BOARD_GOAL_DY
#define DSM_BOARD_GOAL_DY -0.015f
#endif
#ifndef DSM_BOARD_GOAL_DZ
#define DSM_BOARD_GOAL_DZ 0.01f
#endif
#ifndef DSM_BOARD_TICKS_PER_T
#define DSM_BOARD_TICKS_PER_T 2
#endif

_Static_assert(sizeof(dsm_real) == 4, "the board image runs the float build");

static dsm_model model;
static dsm_controller ctl;
static char line[16 + 9 * DSM_MAX_OUT + 2];

static void out(const char *s, size_t len) { (void)write(1, s, len); }

static size_t put_str(char *p, const char *s)
{
    size_t i = 0;
    for (; s[i] != '\0'; ++i) {
        p[i] = s[i];
    }
    return i;
}

static size_t put_uint(char *p, uint32_t v)
{
    char tmp[10];
    size_t n = 0;
    do {
        tmp[n++] = (char)('0' + (v % 10u));
        v /= 10u;
    } while (v != 0u);
    for (size_t i = 0; i < n; ++i) {
        p[i] = tmp[n - 1 - i];
    }
    return n;
}

static size_t put_hex(char *p, dsm_real x)
{
    static const char digits[] = "0123456789abcdef";
    uint32_t u;
    memcpy(&u, &x, sizeof u);
    for (int i = 0; i < 8; ++i) {
        p[i] = digits[(u >> (28 - 4 * i)) & 0xFu];
    }
    return 8;
}

static size_t put_kv(char *p, const char *key, uint32_t v)
{
    size_t n = put_str(p, key);
    return n + put_uint(p + n, v);
}

int main(void)
{
    dsm_status st = dsm_model_load(&model, dsm_params_blob, DSM_PARAMS_BLOB_LEN);
    if (st != DSM_OK) {
        const char *name = dsm_status_name(st);
        out("DSM-BOARD load failed: ", 23);
        out(name, strlen(name));
        out("\n", 1);
        return (int)st;
    }
    st = dsm_controller_init(&ctl, &model, NULL);
    if (st != DSM_OK) {
        return (int)st;
    }
    const int32_t n = model.n, m = model.m, d = model.d;
    dsm_status goal_status = DSM_OK;
    if (m >= 3) {
        dsm_real gx[DSM_MAX_TASK];
        for (int32_t i = 0; i < m; ++i) {
            gx[i] = model.end[i];
        }
        gx[0] += DSM_BOARD_GOAL_DX;
        gx[1] += DSM_BOARD_GOAL_DY;
        gx[2] += DSM_BOARD_GOAL_DZ;
        goal_status = dsm_controller_set_goal(&ctl, gx, NULL);
        if (goal_status != DSM_OK && goal_status != DSM_E_WORKSPACE) {
            return (int)goal_status;
        }
    }
    const int32_t ticks = DSM_BOARD_TICKS_PER_T * model.T;
    size_t p = put_str(line, "DSM-BOARD v1");
    p += put_kv(line + p, " n=", (uint32_t)n);
    p += put_kv(line + p, " m=", (uint32_t)m);
    p += put_kv(line + p, " T=", (uint32_t)model.T);
    p += put_kv(line + p, " ticks=", (uint32_t)ticks);
    p += put_kv(line + p, " goal_status=", (uint32_t)goal_status);
    line[p++] = '\n';
    out(line, p);
    p = put_str(line, "GOAL");
    for (int32_t i = 0; i < d; ++i) {
        line[p++] = ' ';
        p += put_hex(line + p, ctl.g2[i]);
    }
    line[p++] = '\n';
    out(line, p);

    dsm_real theta[DSM_MAX_JOINTS], cmd[DSM_MAX_JOINTS], dtheta[DSM_MAX_JOINTS];
    for (int32_t i = 0; i < n; ++i) {
        theta[i] = model.start[m + i];
    }
    uint32_t errors = 0u;
    dsm_status last = DSM_OK;
    for (int32_t k = 0; k < ticks; ++k) {
        st = dsm_controller_step(&ctl, theta, cmd, dtheta);
        if (st != DSM_OK) {
            ++errors;
            last = st;
        }
        p = put_uint(line, (uint32_t)k);
        for (int32_t i = 0; i < n; ++i) {
            line[p++] = ' ';
            p += put_hex(line + p, cmd[i]);
            theta[i] = cmd[i]; /* ideal plant */
        }
        line[p++] = '\n';
        out(line, p);
    }
    p = put_kv(line, "DSM-END errors=", errors);
    p += put_kv(line + p, " status=", (uint32_t)last);
    line[p++] = '\n';
    out(line, p);
    return errors == 0u ? 0 : (int)last;
}
