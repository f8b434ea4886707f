#!/usr/bin/env bash
# The core on an emulated Cortex-M4F (issue 14): builds the C ABI for
# thumbv7em-none-eabihf, links the runner firmware (adapters/cabi/firmware)
# for QEMU's mps2-an386, runs it under `-icount shift=0`, and runs the same
# cycles on the host. Prints per cycle `instructions N` and
# `stack_peak_bytes N`, the static RAM, and whether every cycle's result
# (action, C_t bits, hash of the whole plan) is the host's bit for bit;
# exits non-zero on any difference. The firmware's link is also the proof
# that no panic is reachable from the C ABI (with a control that must fail). (QEMU writes semihosting output to
# stderr: both streams go to the log.)
#
# Usage: bash .ci/mcu.sh            # install what is missing, build, run, compare
#        MCU_OUT=dir bash .ci/mcu.sh  # keep the logs in dir (default adapters/cabi/target/mcu)
set -euo pipefail
root="$(cd "$(dirname "$0")/.." && pwd)"
cabi="$root/adapters/cabi"
fw="$cabi/firmware"
out="${MCU_OUT:-$cabi/target/mcu}"
mkdir -p "$out"

need=()
command -v qemu-system-arm >/dev/null || need+=(qemu-system-arm)
command -v arm-none-eabi-gcc >/dev/null || need+=(gcc-arm-none-eabi)
command -v arm-none-eabi-size >/dev/null || need+=(binutils-arm-none-eabi)
if [ ${#need[@]} -gt 0 ]; then
  echo "installing ${need[*]}"
  apt-get update -qq
  DEBIAN_FRONTEND=noninteractive apt-get install -y -qq --no-install-recommends "${need[@]}" >/dev/null
fi
rustup target add thumbv7em-none-eabihf >/dev/null 2>&1 || true

# The firmware: the library's panic handler calls an undefined symbol, so
# the link succeeds only if no panic is reachable from the C ABI's calls.
link_firmware() { # library, elf
  arm-none-eabi-gcc -std=c11 -Wall -Wextra -Werror -O2 -mcpu=cortex-m4 -mthumb -mfloat-abi=hard \
    -mfpu=fpv4-sp-d16 -ffreestanding -ffunction-sections -fdata-sections -nostdlib \
    -I"$cabi/include" -T "$fw/link.ld" -Wl,--gc-sections -Wl,--no-warn-execstack -Wl,-Map="$2.map" \
    "$fw/mcu.c" "$fw/cycles.c" "$1" -lgcc -o "$2"
}
cd "$cabi"
thumb=target/thumbv7em-none-eabihf/release/libctrail_cabi.a
cargo build --release --target thumbv7em-none-eabihf --features panic-is-link-error,control-panic
if link_firmware "$thumb" "$out/control.elf" >"$out/control.log" 2>&1; then
  echo "control: a reachable panic linked, but must not"; exit 1
fi
if ! grep -q "undefined reference to .ctrail_panic_is_reachable" "$out/control.log"; then
  echo "control: the link failed for another reason:"; cat "$out/control.log"; exit 1
fi
echo "control: one reachable panic fails the link, as it must"
cargo build --release --target thumbv7em-none-eabihf --features panic-is-link-error
cp "$thumb" "$out/libctrail_cabi-thumbv7em.a"
link_firmware "$out/libctrail_cabi-thumbv7em.a" "$out/ctrail-mcu.elf"
echo "no-panic link: the firmware links with a panic handler that calls an undefined symbol"
cargo build --release
cp target/release/libctrail_cabi.a "$out/libctrail_cabi-host.a"
cc -std=c11 -Wall -Wextra -Werror -O2 -I"$cabi/include" "$fw/host.c" "$fw/cycles.c" \
  "$out/libctrail_cabi-host.a" -lm -pthread -o "$out/ctrail-host-cycles"

echo "firmware: $out/ctrail-mcu.elf"
arm-none-eabi-size -A "$out/ctrail-mcu.elf" | grep -E '^\.(text|data|bss)' || true
read -r text data bss _ < <(arm-none-eabi-size "$out/ctrail-mcu.elf" | tail -1)
echo "flash_bytes $((text + data))"
echo "static_ram_bytes $((data + bss))"

if ! "$out/ctrail-host-cycles" >"$out/host.log"; then
  echo "the host's cycles failed:"; cat "$out/host.log"; exit 1
fi
status=0
timeout 600 qemu-system-arm -machine mps2-an386 -cpu cortex-m4 -nographic -monitor none \
  -serial none -icount shift=0 -semihosting-config enable=on,target=native \
  -kernel "$out/ctrail-mcu.elf" >"$out/mcu.log" 2>&1 || status=$?
cat "$out/mcu.log"
if [ "$status" -ne 0 ]; then
  echo "the firmware failed (exit $status)"; exit 1
fi

grep '^result' "$out/host.log" >"$out/host.results"
grep '^result' "$out/mcu.log" >"$out/mcu.results"
if [ ! -s "$out/host.results" ]; then
  echo "the host ran no cycle"; exit 1
fi
if cmp -s "$out/host.results" "$out/mcu.results"; then
  echo "host results match: $(wc -l <"$out/mcu.results") cycles bit for bit (action, C_t, plan hash)"
else
  echo "host results differ:"
  diff "$out/host.results" "$out/mcu.results" | head -20 || true
  exit 1
fi
