#!/bin/sh
# ctest "arm_image": cross-builds the nRF52832 image and fails unless it fits the chip
# (flash: 512 KB minus the two 4 KB settings pages; RAM: 64 KB incl. the 4 KB stack).
# usage: arm_image.sh FIRMWARE_SOURCE_DIR BUILD_DIR
set -eu
src=$1
out=$2
command -v arm-none-eabi-gcc >/dev/null || { echo "arm-none-eabi-gcc missing (Debian: gcc-arm-none-eabi)"; exit 1; }
cmake -S "$src/ports/nrf52832" -B "$out" -DCMAKE_TOOLCHAIN_FILE="$src/ports/nrf52832/toolchain-arm-none-eabi.cmake" >/dev/null
cmake --build "$out" -j 2 | grep -v '^\[' || true
elf="$out/locar-nrf52832.elf"
test -f "$elf" || { echo "no image built"; exit 1; }
arm-none-eabi-size "$elf"
arm-none-eabi-size -A -d "$elf" | awk '
  $1 == ".text" || $1 == ".ARM.exidx" { flash += $2 }
  $1 == ".data" { flash += $2; ram += $2 }
  $1 == ".bss" || $1 == ".stack" { ram += $2 }
  END {
    limit_flash = 512 * 1024 - 8192; limit_ram = 64 * 1024
    printf "nrf52832 image: flash %d B of %d B (%.1f %%), RAM %d B of %d B (%.1f %%)\n",
           flash, limit_flash, 100 * flash / limit_flash, ram, limit_ram, 100 * ram / limit_ram
    if (flash > limit_flash || ram > limit_ram || flash == 0) exit 1
  }'
