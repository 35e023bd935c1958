#!/usr/bin/env bash
# The Cortex-M4F board image as an image that runs the autonomous mode links it: the board's objects and
# libdsm.a of build/cortex-m4 (run `/work/build.sh cortex-m4` first) linked once more, with dsm_field_load and
# dsm_controller_set_field kept as roots (-Wl,--require-defined: they pull the learnt field, its guard and the
# tick's hook, which the modulation table reaches only through the field a blob loads). Prints the flash
# (text + .data) and static RAM of that image and the text of dsm_field.c (the image holds no dsm_field: a
# caller that runs the mode owns one, sizeof(dsm_field) more RAM).
set -euo pipefail
cd "${DSM_M4_BUILD:-$(dirname "$0")/../build/cortex-m4}"
out=$(mktemp -d)
trap 'rm -rf "$out"' EXIT
arm-none-eabi-gcc -mcpu=cortex-m4 -mthumb -mfpu=fpv4-sp-d16 -mfloat-abi=hard -Os -Wl,--gc-sections \
  -nostartfiles --specs=nano.specs --specs=rdimon.specs -T../../firmware/board/mps2_an386.ld \
  -Wl,--require-defined=dsm_field_load -Wl,--require-defined=dsm_controller_set_field -Wl,-Map="$out/map" \
  firmware/board/CMakeFiles/dsm_board.dir/main.c.obj firmware/board/CMakeFiles/dsm_board.dir/startup.c.obj \
  -o "$out/board.elf" firmware/libdsm.a -lm
read -r text data bss _ < <(arm-none-eabi-size "$out/board.elf" | tail -1)
fld=$(arm-none-eabi-size firmware/CMakeFiles/dsm_obj.dir/src/dsm_field.c.obj | tail -1 | awk '{print $1}')
echo "board image with the learnt field: flash incl. .data $((text + data)) B (text $text, .data $data), static RAM $((data + bss)) B; dsm_field.c.obj text $fld B"
