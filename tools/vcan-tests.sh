#!/usr/bin/env bash
# Runs the integration tests that need a real SocketCAN interface (tests/tests/vcan.rs,
# and the README's real-cell path, tests/tests/real_cell.rs) on vcan0, with can-utils,
# `pegctl`, `cellsim` and `virtual-hdd` beside them:
#   - directly, where the kernel has vcan (a developer's Linux box: `modprobe vcan`);
#   - otherwise inside a throwaway qemu VM (software emulation, TCG) booting Debian's
#     stock kernel, which has vcan, from an initramfs holding busybox, the four CAN
#     modules, can-utils and the test binary with its shared libraries.
# Exits with the tests' status. Anything missing is said loudly and fails the run.
# Needs (VM path): qemu-system-x86, busybox-static, can-utils, apt-get (Debian).
set -euo pipefail
cd "$(dirname "$0")/.."
work=target/vcan-vm
mkdir -p "$work"

fail() { echo "!!! vcan tests NOT RUN: $*" >&2; exit 2; }

# The test binaries, built for this machine: the CAN tests and the README's real-cell
# path (tests/tests/real_cell.rs), which needs vcan0 for its Mini45.
test_binary() {
    cargo test -p integration --test "$1" --no-run --message-format=json 2>/dev/null |
        python3 -c 'import json,sys
for line in sys.stdin:
    m = json.loads(line)
    if m.get("reason") == "compiler-artifact" and m["target"]["name"] == sys.argv[1] and m.get("executable"):
        print(m["executable"])' "$1" || true
}
tests=(vcan real_cell)
bins=()
for t in "${tests[@]}"; do
    b=$(test_binary "$t")
    [ -n "$b" ] && [ -x "$b" ] || fail "could not build the $t test binary"
    bins+=("$b")
done
# The deployment tests run `pegctl` against `cellsim` and `virtual-hdd` in separate
# processes, built as they are deployed (release).
cargo build --release -q -p host --bin pegctl -p tools --bin cellsim --bin virtual-hdd ||
    fail "could not build pegctl, cellsim and virtual-hdd"
export PEGCTL=$PWD/target/release/pegctl CELLSIM=$PWD/target/release/cellsim \
    VIRTUAL_HDD=$PWD/target/release/virtual-hdd
# Extra arguments go to both test binaries (e.g. a test name to run only it).
args=(--include-ignored --test-threads=1 --show-output "$@")

# 1. A kernel with vcan: run directly.
have_vcan() { ip link show vcan0 >/dev/null 2>&1; }
if ! have_vcan && [ "$(id -u)" = 0 ] && modprobe vcan 2>/dev/null; then
    ip link add dev vcan0 type vcan && ip link set vcan0 up || true
fi
if have_vcan; then
    for tool in cansend candump; do command -v $tool >/dev/null || fail "$tool missing (run tools/setup.sh)"; done
    echo "=== vcan tests on this kernel's vcan0"
    status=0
    for b in "${bins[@]}"; do "$b" "${args[@]}" || status=1; done
    exit $status
fi

# 2. No CAN in this kernel: boot one that has it.
echo "=== this kernel has no vcan: running the vcan tests in a qemu VM (TCG)"
for tool in qemu-system-x86_64 busybox cansend candump apt-get apt-cache dpkg-deb python3; do
    command -v $tool >/dev/null || fail "$tool missing (run tools/setup.sh)"
done
busybox_path=$(command -v busybox)
ldd "$busybox_path" >/dev/null 2>&1 && fail "$busybox_path is not static (run tools/setup.sh)"

pkg=$(apt-cache depends linux-image-amd64 2>/dev/null | awk '/Depends: linux-image-[0-9]/ {print $2; exit}')
[ -n "$pkg" ] || fail "no Debian kernel package found (apt-get update first)"
kdir="$work/$pkg"
if [ ! -f "$kdir/vmlinux" ]; then
    rm -rf "$kdir" && mkdir -p "$kdir/x"
    (cd "$kdir" && apt-get download "$pkg" >/dev/null 2>&1) || fail "apt-get download $pkg failed"
    dpkg-deb --fsys-tarfile "$kdir"/*.deb | tar -x -C "$kdir/x" --wildcards './boot/vmlinuz-*' \
        '*/kernel/drivers/net/can/vcan.ko' '*/kernel/drivers/net/can/dev/can-dev.ko' \
        '*/kernel/net/can/can.ko' '*/kernel/net/can/can-raw.ko'
    # An uncompressed kernel boots twice as fast: decompress from the xz magic on.
    python3 - "$kdir"/x/boot/vmlinuz-* "$kdir/vmlinux" <<'EOF'
import lzma, sys
data = open(sys.argv[1], "rb").read()
at = data.find(b"\xfd7zXZ\x00")
if at < 0:
    sys.exit("no xz stream in " + sys.argv[1])
open(sys.argv[2], "wb").write(lzma.LZMADecompressor().decompress(data[at:]))
EOF
    rm -f "$kdir"/*.deb
fi

root="$work/root"
rm -rf "$root" && mkdir -p "$root"/{bin,lib/modules,work,proc,sys,dev,tmp}
cp "$busybox_path" "$root/bin/busybox"
for m in can-dev vcan can can-raw; do
    find "$kdir/x" -name "$m.ko" -exec cp {} "$root/lib/modules/" \;
done
copy_with_libs() {
    cp "$1" "$2"
    ldd "$1" | grep -o '/[^ ]*' | while read -r lib; do
        mkdir -p "$root$(dirname "$lib")" && cp -L "$lib" "$root$lib"
    done
}
for i in "${!tests[@]}"; do copy_with_libs "${bins[$i]}" "$root/work/test-${tests[$i]}"; done
copy_with_libs "$PEGCTL" "$root/work/pegctl"
copy_with_libs "$CELLSIM" "$root/work/cellsim"
copy_with_libs "$VIRTUAL_HDD" "$root/work/virtual-hdd"
for tool in cansend candump; do copy_with_libs "$(command -v $tool)" "$root/bin/$tool"; done
cat > "$root/init" <<EOF
#!/bin/busybox sh
/bin/busybox --install -s /bin
export PATH=/bin
mount -t proc proc /proc; mount -t sysfs sys /sys; mount -t devtmpfs dev /dev
mkdir -p /dev/pts && mount -t devpts -o ptmxmode=0666 devpts /dev/pts && ln -sf pts/ptmx /dev/ptmx
for m in can-dev vcan can can-raw; do insmod /lib/modules/\$m.ko || echo "insmod \$m failed"; done
ip link set lo up
ip link add dev vcan0 type vcan && ip link set vcan0 up
cd /work && export PEGCTL=/work/pegctl CELLSIM=/work/cellsim VIRTUAL_HDD=/work/virtual-hdd
status=0
for t in ${tests[*]}; do ./test-\$t ${args[*]} || status=1; done
echo "VCAN-TESTS-EXIT=\$status"
poweroff -f
EOF
chmod +x "$root/init"
(cd "$root" && find . | busybox cpio -o -H newc 2>/dev/null | gzip -1) > "$work/initramfs.cpio.gz"

log="$work/console.log"
start=$(date +%s.%N)
timeout 900 qemu-system-x86_64 -accel tcg -M pc -cpu max -smp 2 -m 1024 \
    -nodefaults -display none -monitor none -serial stdio -no-reboot \
    -kernel "$kdir/vmlinux" -initrd "$work/initramfs.cpio.gz" \
    -append "console=ttyS0 panic=-1 quiet" | tee "$log" || true
end=$(date +%s.%N)
code=$(sed -n 's/.*VCAN-TESTS-EXIT=\([0-9]*\).*/\1/p' "$log" | tail -n 1)
echo "=== VM run took $(python3 -c "print(round($end - $start, 1))") s"
[ -n "$code" ] || { echo "!!! the VM ended without reporting the tests' exit code (boot failure, panic or timeout): see $log" >&2; exit 2; }
exit "$code"
