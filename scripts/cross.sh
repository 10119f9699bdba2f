#!/usr/bin/env bash
# Cross-builds the onboard code (docs/onboard.md, "Onboard ARM build").
#
#   scripts/cross.sh TARGET [build|test|unit|models|setup]
#
# TARGET
#   aarch64-unknown-linux-gnu      firmware-agent, profile `onboard` (64-bit ARM Linux)
#   armv7-unknown-linux-gnueabihf  firmware-agent, profile `onboard` (32-bit ARM Linux)
#   thumbv7em-none-eabihf          the `proto` crate (Cortex-M4F/M7: no_std, no alloc)
# build (default)  builds, prints `file` and the size of the result.
# test             (Linux targets) `unit`, then `models`:
# unit             the proto and firmware_agent unit tests and the int8
#                  policy parity test, built for TARGET and run under qemu-user;
# models           the onboard binary (build it first) on every model file
#                  the fuzzer found, through the native test harness.
# setup            only installs the Debian packages every mode needs (so
#                  that two modes can then run side by side: apt is one at a time).
#
# Toolchain: the `cargo` on PATH (rustup's) when its sysroot has TARGET's
# standard library (`rustup target add TARGET`); otherwise Debian's
# rustc-web/cargo-web with the multiarch libstd-rust-web-dev (thumbv7em:
# rust-web-src and `-Z build-std=core`). CROSS_TOOLCHAIN=rustup|debian
# forces one. Missing Debian packages (cross gcc, libc, qemu, Debian's
# toolchain) are installed with apt-get, as root or through sudo.
#
# Environment
#   CROSS_TARGET_DIR   target directory, default "${CARGO_TARGET_DIR:-target}-cross"
#                      (apart from the native one: another compiler and flags)
#   ONBOARD_MAX_BYTES  build: fail if the binary is larger (bytes)
set -euo pipefail
cd "$(dirname "$0")/.."

usage() {
    sed -n '2,27p' "$0" | sed 's/^# \{0,1\}//' >&2
    exit 2
}
[ $# -ge 1 ] && [ $# -le 2 ] || usage
target=$1
mode=${2:-build}
case "$mode" in build | test | unit | models | setup) ;; *) usage ;; esac

case "$target" in
    aarch64-unknown-linux-gnu)
        debarch=arm64 gnu=aarch64-linux-gnu qemu=qemu-aarch64-static ;;
    armv7-unknown-linux-gnueabihf)
        debarch=armhf gnu=arm-linux-gnueabihf qemu=qemu-arm-static ;;
    thumbv7em-none-eabihf)
        debarch="" gnu="" qemu=""
        [ "$mode" = build ] || { echo "$target: nothing to run tests on (build only)" >&2; exit 2; } ;;
    *) usage ;;
esac

sudo=""
[ "$(id -u)" -eq 0 ] || sudo=sudo

# Installs the Debian packages among "$@" that are not installed yet.
apt_install() {
    local missing=() p
    for p in "$@"; do
        dpkg-query -W -f='${Status}' "$p" 2>/dev/null | grep -q 'install ok installed' || missing+=("$p")
    done
    [ ${#missing[@]} -gt 0 ] || return 0
    if ! command -v apt-get >/dev/null 2>&1; then
        echo "cross.sh: not a Debian system; install the equivalents of: ${missing[*]}" >&2
        return 1
    fi
    echo "== apt-get install ${missing[*]}"
    local arch
    for p in "${missing[@]}"; do
        case "$p" in
            *:*)
                arch=${p#*:}
                dpkg --print-foreign-architectures | grep -qx "$arch" || $sudo dpkg --add-architecture "$arch"
                ;;
        esac
    done
    $sudo apt-get update -q
    $sudo env DEBIAN_FRONTEND=noninteractive apt-get install -y -q --no-install-recommends "${missing[@]}"
}

toolchain=${CROSS_TOOLCHAIN:-}
if [ -z "$toolchain" ]; then
    if command -v rustc >/dev/null 2>&1 && [ -d "$(rustc --print sysroot)/lib/rustlib/$target/lib" ]; then
        toolchain=rustup
    else
        toolchain=debian
    fi
fi

t0=$(date +%s)
pkgs=()
[ -z "$gnu" ] || pkgs+=("gcc-$gnu" "libc6-dev-$debarch-cross")
case "$mode" in
    build) pkgs+=(file) ;;
    setup) pkgs+=(file qemu-user-static) ;;
    *) pkgs+=(qemu-user-static) ;;
esac
case "$toolchain" in
    rustup) cargo=(cargo) ;;
    debian)
        pkgs+=(rustc-web cargo-web)
        if [ -n "$debarch" ]; then pkgs+=("libstd-rust-web-dev:$debarch"); else pkgs+=(rust-web-src); fi
        # Debian's cargo and rustc (/usr/bin), not rustup's shims, which
        # come first on a developer's PATH.
        unset RUSTC RUSTDOC RUSTUP_TOOLCHAIN
        cargo=(env PATH=/usr/bin:/bin /usr/bin/cargo)
        ;;
    *) echo "CROSS_TOOLCHAIN must be rustup or debian" >&2; exit 2 ;;
esac
apt_install "${pkgs[@]}"
echo "== toolchain: $toolchain ($("${cargo[@]}" --version)); packages ready in $(( $(date +%s) - t0 )) s"
[ "$mode" != setup ] || exit 0

native_target_dir="${CARGO_TARGET_DIR:-target}"
export CARGO_TARGET_DIR="${CROSS_TARGET_DIR:-${CARGO_TARGET_DIR:-target}-cross}"
export CARGO_TERM_COLOR="${CARGO_TERM_COLOR:-never}"
if [ -n "$gnu" ]; then
    # Linker and C compiler (ring, tract-linalg's kernels) for TARGET only,
    # and qemu-user as the runner of its test binaries; native builds keep
    # their defaults.
    # qemu-user's root for the dynamic loader and libc: the multiarch
    # libc6:$debarch where it is installed (Debian's libstd-rust-web-dev
    # pulls it in), else the cross libc. Never `-L /usr/$gnu` with multiarch
    # present: that loader (libc6-$debarch-cross) then finds the multiarch
    # libc.so.6 of another build through ld.so.cache, and the mismatch
    # hangs glibc's pthread_create (every test binary spawns threads).
    if [ -e "/lib/$gnu/libc.so.6" ]; then qemu_root=/; else qemu_root=/usr/$gnu; fi
    var=$(echo "$target" | tr 'a-z-' 'A-Z_')
    export "CARGO_TARGET_${var}_LINKER=$gnu-gcc"
    export "CARGO_TARGET_${var}_RUNNER=$qemu -L $qemu_root"
    export "CC_${target//-/_}=$gnu-gcc"
fi

t1=$(date +%s)
if [ "$target" = thumbv7em-none-eabihf ]; then
    # core alone: proto must need neither std nor alloc. Debian's toolchain
    # has no prebuilt core for it, so it is built from rust-web-src
    # (RUSTC_BOOTSTRAP allows -Z on a stable compiler).
    if [ "$toolchain" = debian ]; then
        RUSTC_BOOTSTRAP=1 "${cargo[@]}" build --locked --release -p proto --target "$target" -Z build-std=core
    else
        "${cargo[@]}" build --locked --release -p proto --target "$target"
    fi
    echo "== proto built for $target in $(( $(date +%s) - t1 )) s:"
    ls -l "$CARGO_TARGET_DIR/$target/release/libproto.rlib"
    exit 0
fi

if [ "$mode" = test ] || [ "$mode" = unit ]; then
    # One build for both packages, and dependencies unoptimised: the
    # native test profile optimises them (opt-level 2) because the SIL and
    # training tests run long, but here they only run unit tests and one
    # decision under qemu. Measured cold on 2 cores: 1 563 s of build with
    # opt-level 2 against 356 s with 0, and the qemu run 35 s against
    # 136 s. tract-linalg's matrix kernels are assembly either way, so the
    # parity decision runs the same kernels as the onboard binary. Two small
    # crates keep opt-level 2: sha2 (every frame's HMAC) and proptest, which
    # unoptimised made proto's property tests take 111 s under qemu
    # against 13 s.
    "${cargo[@]}" test --locked --target "$target" \
        --config 'profile.dev.package."*".opt-level=0' \
        --config 'profile.dev.package.sha2.opt-level=2' \
        --config 'profile.dev.package.proptest.opt-level=2' \
        -p proto -p firmware_agent --lib --test onboard_parity
    echo "== $target tests (build and qemu run) in $(( $(date +%s) - t1 )) s"
    [ "$mode" = test ] || exit 0
fi
if [ "$mode" = test ] || [ "$mode" = models ]; then
    # The onboard binary itself (panic = "abort") on each ONNX file that
    # once made tract panic: refused with a clear error, never an abort
    # (firmware_agent/tests/onboard_models.rs). The harness is native (the
    # PATH's cargo and the native target directory, where the test command
    # built it); only the agent runs under qemu-user.
    t2=$(date +%s)
    bin="$CARGO_TARGET_DIR/$target/onboard/firmware-agent"
    [ -x "$bin" ] || { echo "cross.sh: $bin is missing: run scripts/cross.sh $target build first" >&2; exit 1; }
    MAGEC_ONBOARD_BIN="$bin" MAGEC_ONBOARD_RUNNER="$qemu -L $qemu_root" CARGO_TARGET_DIR="$native_target_dir" \
        cargo test --locked -p firmware_agent --test onboard_models -- --ignored
    echo "== onboard binary on the fuzzer's model files in $(( $(date +%s) - t2 )) s"
    exit 0
fi

"${cargo[@]}" build --locked --profile onboard --target "$target" -p firmware_agent --bin firmware-agent
bin="$CARGO_TARGET_DIR/$target/onboard/firmware-agent"
bytes=$(stat -c %s "$bin")
echo "== firmware-agent for $target built in $(( $(date +%s) - t1 )) s"
file "$bin"
echo "size: $bytes bytes ($(( bytes / 1024 )) KiB)"
if [ -n "${ONBOARD_MAX_BYTES:-}" ] && [ "$bytes" -gt "$ONBOARD_MAX_BYTES" ]; then
    echo "cross.sh: $bin is $bytes bytes, over the limit of $ONBOARD_MAX_BYTES" >&2
    exit 1
fi
