/* test_modulation.c - the table of modulation modes (dsm/dsm_modulation.h): the shipped modes at their codes,
 * every other code refused by the table, the controller and the loader. */
#include "dsm_test.h"

static uint8_t blob[16384];
static dsm_model model;
static dsm_controller ctl;

static void put_u32(uint8_t *p, uint32_t v)
{
    for (int i = 0; i < 4; ++i) p[i] = (uint8_t)(v >> (8 * i));
}

/* the blob of s as version 2 (ρ_full 0.8) with the given flags; returns its length */
static size_t blob_v2(const test_spec *s, uint32_t flags)
{
    const size_t len = test_write_blob(s, blob, sizeof blob);
    put_u32(blob + 4, 2u);
    put_u32(blob + 12, flags);
    put_u32(blob + 40, DSM_BLOB_DEFAULT_RHO_FULL);
    test_fix_crc(blob, len);
    return len;
}

int main(void)
{
    /* the table: the shipped modes at their codes, every other code empty */
    const dsm_modulation_mode *mode = NULL;
    CHECK_EQ_INT(dsm_modulation_get(DSM_MODULATION_VELOCITY, &mode), DSM_OK);
    CHECK(mode != NULL && strcmp(mode->name, "velocity") == 0);
    CHECK(mode != NULL && mode->desired != NULL && mode->advance != NULL && mode->desired_fast != NULL &&
          mode->advance_fast != NULL);
    CHECK_EQ_INT(dsm_modulation_get(DSM_MODULATION_ACCELERATION, &mode), DSM_OK);
    CHECK(mode != NULL && strcmp(mode->name, "acceleration") == 0 && mode->field_tick == NULL);
    CHECK_EQ_INT(dsm_modulation_get(DSM_MODULATION_AUTONOMOUS, &mode), DSM_OK);
    CHECK(mode != NULL && strcmp(mode->name, "autonomous") == 0 && mode->field_tick != NULL);
    const int32_t unknown[] = {-1, 3, 4, 7, DSM_MODULATION_CODES - 1, DSM_MODULATION_CODES, 1000, INT32_MIN};
    for (size_t i = 0; i < sizeof unknown / sizeof unknown[0]; ++i) {
        mode = (const dsm_modulation_mode *)&ctl; /* anything but NULL: the call must clear it */
        CHECK_EQ_INT(dsm_modulation_get(unknown[i], &mode), DSM_E_ARG);
        CHECK(mode == NULL);
    }
    int known = 0;
    for (int32_t k = 0; k < DSM_MODULATION_CODES; ++k) known += dsm_modulation_get(k, &mode) == DSM_OK;
    CHECK_EQ_INT(known, 3);
    CHECK_EQ_INT(dsm_modulation_get(0, NULL), DSM_E_ARG);

    /* names to codes */
    int32_t code = -5;
    CHECK_EQ_INT(dsm_modulation_code("velocity", &code), DSM_OK);
    CHECK_EQ_INT(code, DSM_MODULATION_VELOCITY);
    CHECK_EQ_INT(dsm_modulation_code("acceleration", &code), DSM_OK);
    CHECK_EQ_INT(code, DSM_MODULATION_ACCELERATION);
    CHECK_EQ_INT(dsm_modulation_code("autonomous", &code), DSM_OK);
    CHECK_EQ_INT(code, DSM_MODULATION_AUTONOMOUS);
    const char *bad[] = {"", "jerk", "velocit", "velocityx", "Velocity", "0"};
    for (size_t i = 0; i < sizeof bad / sizeof bad[0]; ++i) {
        code = -5;
        CHECK_EQ_INT(dsm_modulation_code(bad[i], &code), DSM_E_ARG);
        CHECK_EQ_INT(code, -5);
    }
    CHECK_EQ_INT(dsm_modulation_code(NULL, &code), DSM_E_ARG);
    CHECK_EQ_INT(dsm_modulation_code("velocity", NULL), DSM_E_ARG);

    /* the controller: an unknown code is refused at init, and in a tick when set afterwards (nothing advances) */
    test_spec s;
    test_spec_hoap2(&s, 4, 100);
    size_t len = test_write_blob(&s, blob, sizeof blob);
    CHECK_EQ_INT(dsm_model_load(&model, blob, len), DSM_OK);
    dsm_controller_config cfg;
    CHECK_EQ_INT(dsm_controller_config_default(&model, &cfg), DSM_OK);
    for (size_t i = 0; i < sizeof unknown / sizeof unknown[0]; ++i) {
        cfg.modulation = unknown[i];
        CHECK_EQ_INT(dsm_controller_init(&ctl, &model, &cfg), DSM_E_ARG);
    }
    cfg.modulation = DSM_MODULATION_VELOCITY;
    CHECK_EQ_INT(dsm_controller_init(&ctl, &model, &cfg), DSM_OK);
    dsm_real th[DSM_MAX_JOINTS], cmd[DSM_MAX_JOINTS], dth[DSM_MAX_JOINTS];
    for (int i = 0; i < 5; ++i) th[i] = model.start[3 + i];
    CHECK_EQ_INT(dsm_controller_step(&ctl, th, cmd, dth), DSM_OK);
    const dsm_real s1 = ctl.s1_xi[0], v2 = ctl.s2_v[0];
    ctl.cfg.modulation = 3;
    CHECK_EQ_INT(dsm_controller_step(&ctl, th, cmd, dth), DSM_E_ARG);
    CHECK_EQ_INT(ctl.k, 1);
    CHECK(ctl.s1_xi[0] == s1 && ctl.s2_v[0] == v2);
    for (int i = 0; i < 5; ++i) CHECK(cmd[i] == ctl.last_cmd[i] && dth[i] == 0);
    /* the autonomous mode without a field bound: DSM_E_NOT_INIT, nothing advances */
    ctl.cfg.modulation = DSM_MODULATION_AUTONOMOUS;
    CHECK_EQ_INT(dsm_controller_step(&ctl, th, cmd, dth), DSM_E_NOT_INIT);
    CHECK_EQ_INT(ctl.k, 1);
    CHECK(ctl.s1_xi[0] == s1 && ctl.s2_v[0] == v2);
    for (int i = 0; i < 5; ++i) CHECK(cmd[i] == ctl.last_cmd[i] && dth[i] == 0);
    CHECK_EQ_INT(dsm_controller_set_field(&ctl, NULL), DSM_OK);
    CHECK_EQ_INT(dsm_controller_set_field(NULL, NULL), DSM_E_ARG);
    ctl.cfg.modulation = DSM_MODULATION_VELOCITY;
    CHECK_EQ_INT(dsm_controller_step(&ctl, th, cmd, dth), DSM_OK);
    CHECK_EQ_INT(ctl.k, 2);

    /* the loader: the mode code of the flags (bit 0, bits 4-7 in version 2) must name a mode of the table */
    CHECK_EQ_INT(dsm_model_load(&model, blob, blob_v2(&s, 0u)), DSM_OK);
    CHECK_EQ_INT(model.modulation, DSM_MODULATION_VELOCITY);
    CHECK_EQ_INT(dsm_model_load(&model, blob, blob_v2(&s, DSM_FLAG_ACCELERATION | DSM_FLAG_PHASE)), DSM_OK);
    CHECK_EQ_INT(model.modulation, DSM_MODULATION_ACCELERATION);
    /* code 2 (autonomous) is refused in a version-2 blob: its field section is version 3's */
    for (uint32_t c = 2; c < (uint32_t)DSM_MODULATION_CODES; ++c) {
        const uint32_t flags = (c & 1u) | ((c >> 1) << 4);
        CHECK_EQ_INT(DSM_FLAGS_MODE(flags), (int32_t)c);
        CHECK_EQ_INT(dsm_model_load(&model, blob, blob_v2(&s, flags)), DSM_E_FORMAT);
    }
    s.flags = 0x10u; /* version 1 has no high mode bits */
    len = test_write_blob(&s, blob, sizeof blob);
    CHECK_EQ_INT(dsm_model_load(&model, blob, len), DSM_E_FORMAT);
    TEST_MAIN_END();
}
