#!/usr/bin/env bash
# The Cortex-M4F board image as an image that sets obstacles links it: the board's objects and libdsm.a of
# build/cortex-m4 (run `/work/build.sh cortex-m4` first) linked once more, with dsm_controller_set_obstacles
# kept as a root (-Wl,--require-defined: it pulls the avoidance stage and the goal check the tick reaches
# through pointers). Prints the flash (text + .data) and static RAM of that image and the stage's own text.
set -euo pipefail
cd "${DSM_M4_BUILD:-$(dirname "$0")/../build/cortex-m4}"
out=$(mktemp -d)
trap 'rm -rf "$out"' EXIT
arm-none-eabi-gcc -mcpu=cortex-m4 -mthumb -mfpu=fpv4-sp-d16 -mfloat-abi=hard -Os -Wl,--gc-sections \
  -nostartfiles --specs=nano.specs --specs=rdimon.specs -T../../firmware/board/mps2_an386.ld \
  -Wl,--require-defined=dsm_controller_set_obstacles -Wl,-Map="$out/map" \
  firmware/board/CMakeFiles/dsm_board.dir/main.c.obj firmware/board/CMakeFiles/dsm_board.dir/startup.c.obj \
  -o "$out/board.elf" firmware/libdsm.a -lm
read -r text data bss _ < <(arm-none-eabi-size "$out/board.elf" | tail -1)
obst=$(arm-none-eabi-size firmware/CMakeFiles/dsm_obj.dir/src/dsm_obstacle.c.obj | tail -1 | awk '{print $1}')
echo "board image with the avoidance stage: flash incl. .data $((text + data)) B (text $text, .data $data), static RAM $((data + bss)) B; dsm_obstacle.c.obj text $obst B"
