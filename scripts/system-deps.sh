#!/usr/bin/env bash
# Debian packages the MuJoCo scene needs to render offscreen through Mesa's EGL (llvmpipe),
# openssl for the rig's TLS certificates (scripts/make-rig-certs.sh), and Debian's Chromium
# (with its driver) for the operator page's browser tests (tests/ui; Playwright drives the
# system browser: its own browser download is not used).
# Installs only what is missing; needs root (or sudo) when something is missing.
set -euo pipefail
packages=(libegl1 libegl-mesa0 libgl1-mesa-dri libopengl0 openssl chromium chromium-driver)
missing=()
for p in "${packages[@]}"; do
  dpkg -s "$p" >/dev/null 2>&1 || missing+=("$p")
done
[ ${#missing[@]} -eq 0 ] && exit 0
echo "installing ${missing[*]}"
sudo_cmd=""
[ "$(id -u)" -eq 0 ] || sudo_cmd="sudo"
$sudo_cmd apt-get update -qq
DEBIAN_FRONTEND=noninteractive $sudo_cmd apt-get install -y -qq "${missing[@]}"
