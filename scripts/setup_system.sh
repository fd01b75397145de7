#!/usr/bin/env bash
# System packages the simulators need on Debian bookworm (see README "Set-up").
#  - MuJoCo (robosuite) renders on the CPU through EGL or OSMesa.
#  - SAPIEN (ManiSkill3) needs Vulkan on llvmpipe ("lavapipe") from Mesa >= 25, which bookworm only
#    has in bookworm-backports: bookworm's Mesa 22.3 reports "Failed to find a supported physical device".
#  - Chromium (headless) is what tests/test_report.py opens `harness report` pages in.
# Installs only what is missing, and only as root; otherwise prints the exact commands to run.
set -euo pipefail

GL_PKGS=(libegl1 libegl-mesa0 libgl1-mesa-dri libosmesa6 libvulkan1 chromium)
BACKPORTS_LIST=/etc/apt/sources.list.d/bookworm-backports.sources

missing=()
for p in "${GL_PKGS[@]}"; do
  dpkg-query -W -f='${Status}' "$p" 2>/dev/null | grep -q "install ok installed" || missing+=("$p")
done
mesa_ver=$(dpkg-query -W -f='${Version}' mesa-vulkan-drivers 2>/dev/null || true)
need_mesa=1
if [ -n "$mesa_ver" ] && dpkg --compare-versions "$mesa_ver" ge 25; then need_mesa=0; fi

if [ ${#missing[@]} -eq 0 ] && [ $need_mesa -eq 0 ]; then
  echo "[setup_system] system packages present (mesa-vulkan-drivers $mesa_ver)"
  exit 0
fi

if [ "$(id -u)" != 0 ]; then
  echo "[setup_system] missing system packages: ${missing[*]} $([ $need_mesa = 1 ] && echo 'mesa-vulkan-drivers>=25')" >&2
  echo "[setup_system] run as root:  sudo bash scripts/setup_system.sh" >&2
  exit 1
fi

export DEBIAN_FRONTEND=noninteractive
if [ $need_mesa -eq 1 ] && ! grep -rqs "bookworm-backports" /etc/apt/sources.list /etc/apt/sources.list.d/; then
  # Same archive and keyring as the machine's own debian.sources, backports suite only.
  uri=$(awk '/^URIs:/ && $2 ~ /debian\/?$/ {print $2; exit}' /etc/apt/sources.list.d/debian.sources 2>/dev/null || true)
  [ -n "$uri" ] || uri="http://deb.debian.org/debian"
  cat > "$BACKPORTS_LIST" <<SRC
Types: deb
URIs: $uri
Suites: bookworm-backports
Components: main
Signed-By: /usr/share/keyrings/debian-archive-keyring.gpg
SRC
  echo "[setup_system] added $BACKPORTS_LIST"
fi
apt-get update -qq
if [ ${#missing[@]} -gt 0 ]; then
  apt-get install -y -qq --no-install-recommends "${missing[@]}"
fi
if [ $need_mesa -eq 1 ]; then
  apt-get install -y -qq --no-install-recommends -t bookworm-backports mesa-vulkan-drivers
fi
echo "[setup_system] done: mesa-vulkan-drivers $(dpkg-query -W -f='${Version}' mesa-vulkan-drivers)"
