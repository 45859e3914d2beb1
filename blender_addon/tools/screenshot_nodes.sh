#!/usr/bin/env bash
# Remake docs/images/blender_node_tree.png and docs/images/blender_composite_tree.png: depthkey's
# node trees in the compositor node editor of a real Blender (the bpy module has no UI).
#
# A docs tool, not run by CI. Needs root (debootstrap, chroot, mount) on a Debian-like host with
# network access to a Debian mirror. Blender runs in a Debian 13 (trixie) chroot, Blender 4.3.2,
# under Xvfb with Mesa's llvmpipe (software OpenGL 4.5), so the host keeps its own packages:
#
#   setup   debootstrap --variant=minbase trixie $CHROOT, then apt-get install blender xvfb ...
#   shoot   make the sample result EXR with the project's Python (samples/make_composite_blend.py),
#           bind-mount the checkout read-only into the chroot, run
#             xvfb-run -s "-screen 0 1920x1080x24" blender --factory-startup \
#               --python blender_addon/tools/screenshot_nodes.py -- --result ... --out-dir ...
#           copy the PNGs to docs/images and optimise them (optipng, lossless)
#
# Usage: blender_addon/tools/screenshot_nodes.sh [setup|shoot|all]   (default: all; setup is
# skipped when the chroot already has Blender). CHROOT (default /opt/trixie), MIRROR and PY
# (default .venv/bin/python) may be set in the environment; RESULT=<a depthkey result EXR> skips
# processing the sample plate.
set -euo pipefail

REPO="$(cd "$(dirname "${BASH_SOURCE[0]}")/../.." && pwd)"
CHROOT="${CHROOT:-/opt/trixie}"
MIRROR="${MIRROR:-http://deb.debian.org/debian}"
PY="${PY:-$REPO/.venv/bin/python}"
PACKAGES="blender xvfb xauth x11-utils mesa-utils libgl1-mesa-dri imagemagick optipng"

setup() {
    if [ -x "$CHROOT/usr/bin/blender" ]; then
        echo "screenshot_nodes.sh: $CHROOT already has $(chroot "$CHROOT" blender --version 2>/dev/null | head -1)"
        return
    fi
    command -v debootstrap >/dev/null || { apt-get update && apt-get install -y debootstrap; }
    debootstrap --variant=minbase trixie "$CHROOT" "$MIRROR"
    ln -sf /proc/self/mounts "$CHROOT/etc/mtab"
    chroot "$CHROOT" apt-get update
    chroot "$CHROOT" env DEBIAN_FRONTEND=noninteractive apt-get install -y --no-install-recommends $PACKAGES
}

unmount_all() {
    for m in "$CHROOT/repo" "$CHROOT/dev/shm" "$CHROOT/dev" "$CHROOT/proc"; do
        if mountpoint -q "$m"; then umount "$m"; fi
    done
}

shoot() {
    local work="$CHROOT/tmp/depthkey-shots"
    rm -rf "$work" && mkdir -p "$work/out" "$CHROOT/repo"
    # The sample result (RGB, depth.Z in metres, key.A) from the project's own core and bpy 5.0.
    if [ -n "${RESULT:-}" ]; then
        mkdir -p "$work/composite" && cp "$RESULT" "$work/composite/studio.depthkey.1001.exr"
    else
        "$PY" "$REPO/samples/make_composite_blend.py" --out "$work/composite"
    fi

    trap unmount_all EXIT
    mount -t proc proc "$CHROOT/proc"
    mount --bind /dev "$CHROOT/dev"
    mount -t tmpfs tmpfs "$CHROOT/dev/shm"
    mount --bind "$REPO" "$CHROOT/repo"
    mount -o remount,bind,ro "$CHROOT/repo"

    # --capture auto: Blender's own screenshot comes out black with llvmpipe under Xvfb, so the
    # script reads the pixels back from the X server (ImageMagick's import) instead.
    chroot "$CHROOT" env PYTHONDONTWRITEBYTECODE=1 HOME=/tmp/depthkey-shots \
        timeout 600 xvfb-run -a -s "-screen 0 1920x1080x24" \
        blender --factory-startup --python-exit-code 1 \
        --python /repo/blender_addon/tools/screenshot_nodes.py -- \
        --result /tmp/depthkey-shots/composite/studio.depthkey.1001.exr --out-dir /tmp/depthkey-shots/out

    unmount_all
    trap - EXIT
    for png in blender_node_tree.png blender_composite_tree.png; do
        chroot "$CHROOT" optipng -quiet -o2 -strip all "/tmp/depthkey-shots/out/$png"
        cp "$work/out/$png" "$REPO/docs/images/$png"
        echo "screenshot_nodes.sh: docs/images/$png ($(stat -c %s "$REPO/docs/images/$png") bytes)"
    done
    rm -rf "$work"
}

case "${1:-all}" in
    setup) setup ;;
    shoot) shoot ;;
    all) setup; shoot ;;
    *) echo "usage: $0 [setup|shoot|all]" >&2; exit 2 ;;
esac
