#!/usr/bin/env bash
# The Cortex-M4F board image as an image that runs the autonomous mode links it: dsm_field_load and
# dsm_controller_set_field kept as roots (they pull the learnt field, its guard and the tick's hook, which the
# modulation table reaches only through the field a blob loads). Prints the flash (text + .data) and static RAM
# of that image and the text of dsm_field.c (the image holds no dsm_field: a caller that runs the mode owns one,
# sizeof(dsm_field) more RAM) (bench/m4_relink.sh).
exec bash "$(dirname "$0")/m4_relink.sh" "the learnt field" dsm_field.c dsm_field_load dsm_controller_set_field
