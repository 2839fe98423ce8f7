#!/usr/bin/env bash
# The HDD firmware's checks (called by tools/test.sh):
#   tools/firmware-tests.sh lint    cargo fmt --check and clippy -D warnings on the firmware workspace
#   tools/firmware-tests.sh build   release build for thumbv7em-none-eabihf, then flash and RAM use
#   tools/firmware-tests.sh qemu    the shared arithmetic on qemu's Cortex-M4F (firmware/qemu-tests)
set -u
cd "$(dirname "$0")/../firmware"

case "${1:-}" in
lint)
    # -p, not --all: --all would also walk the root workspace through the path dependency.
    cargo fmt -p hdd-firmware -p qemu-tests -- --check && cargo clippy --workspace -- -D warnings
    ;;
build)
    cargo build --release -p hdd-firmware || exit 1
    elf=target/thumbv7em-none-eabihf/release/hdd-firmware
    size_tool=$(command -v arm-none-eabi-size || command -v llvm-size) || {
        echo "!!! MISSING: no arm-none-eabi-size (apt: binutils-arm-none-eabi) or llvm-size to measure $elf"
        exit 1
    }
    # Flash holds code, constants and the initial values of .data; RAM holds .data,
    # .bss and .uninit (the defmt RTT buffer). The stack comes on top of RAM's figure.
    "$size_tool" -A "$elf" | awk -v elf="$elf" '
        $1 == ".vector_table" || $1 == ".text" || $1 == ".rodata" { flash += $2 }
        $1 == ".data" { flash += $2; ram += $2 }
        $1 == ".bss" || $1 == ".uninit" { ram += $2 }
        END { printf "%s: flash %d bytes (%.1f KiB of 1024 KiB), static RAM %d bytes (%.1f KiB of 128 KiB)\n",
                     elf, flash, flash / 1024, ram, ram / 1024 }'
    ;;
qemu)
    # The package's own .cargo/config.toml makes qemu-system-arm the runner.
    cd qemu-tests && timeout 300 cargo run --release
    ;;
*)
    echo "usage: $0 lint|build|qemu" >&2
    exit 2
    ;;
esac
