#!/usr/bin/env bash
# The Cortex-M4F board image linked once more with extra roots: the board's objects and libdsm.a of
# build/cortex-m4 (run `/work/build.sh cortex-m4` first), each ROOT kept (-Wl,--require-defined: it pulls the
# code the tick reaches only through pointers it sets). Prints the flash (text + .data) and static RAM of that
# image and the text of the runtime source SRC, as "board image with WHAT: ...".
# usage: bench/m4_relink.sh WHAT SRC ROOT [ROOT ...]   (bench/m4_obstacles.sh, bench/m4_field.sh)
set -euo pipefail
what=$1 src=$2
shift 2
roots=()
for r in "$@"; do roots+=("-Wl,--require-defined=$r"); done
cd "${DSM_M4_BUILD:-$(dirname "$0")/../build/cortex-m4}"
out=$(mktemp -d)
trap 'rm -rf "$out"' EXIT
arm-none-eabi-gcc -mcpu=cortex-m4 -mthumb -mfpu=fpv4-sp-d16 -mfloat-abi=hard -Os -Wl,--gc-sections \
  -nostartfiles --specs=nano.specs --specs=rdimon.specs -T../../firmware/board/mps2_an386.ld \
  "${roots[@]}" -Wl,-Map="$out/map" \
  firmware/board/CMakeFiles/dsm_board.dir/main.c.obj firmware/board/CMakeFiles/dsm_board.dir/startup.c.obj \
  -o "$out/board.elf" firmware/libdsm.a -lm
read -r text data bss _ < <(arm-none-eabi-size "$out/board.elf" | tail -1)
own=$(arm-none-eabi-size "firmware/CMakeFiles/dsm_obj.dir/src/$src.obj" | tail -1 | awk '{print $1}')
echo "board image with $what: flash incl. .data $((text + data)) B (text $text, .data $data), static RAM $((data + bss)) B; $src.obj text $own B"
