#!/usr/bin/env bash
# A base image for docker/Dockerfile from Debian packages, for a machine that reaches no image
# registry (Debian's mirror is enough):
#   docker/base-from-debian.sh [IMAGE]          (default odfdist-base:bookworm)
#   docker build --build-arg BASE=odfdist-base:bookworm -f docker/Dockerfile -t odfdist:latest .
# debootstrap (minbase, with python3 and its venv module) into a temporary folder, then docker import.
# ODFDIST_DEBIAN_SUITE (bookworm: Python 3.11) and ODFDIST_DEBIAN_MIRROR override the defaults.
set -euo pipefail
image=${1:-odfdist-base:bookworm}
suite=${ODFDIST_DEBIAN_SUITE:-bookworm}
mirror=${ODFDIST_DEBIAN_MIRROR:-http://deb.debian.org/debian}
if ! command -v debootstrap >/dev/null; then
    echo "base-from-debian.sh: needs debootstrap (apt-get install debootstrap)" >&2
    exit 2
fi
root=$(mktemp -d)
trap 'rm -rf "$root"' EXIT
debootstrap --variant=minbase --include=python3,python3-venv,ca-certificates "$suite" "$root" "$mirror" >&2
rm -rf "$root"/var/lib/apt/lists/* "$root"/var/cache/apt/*.bin
tar -C "$root" -c . | docker import -c 'CMD ["/bin/bash"]' - "$image" >/dev/null
echo "$image"
