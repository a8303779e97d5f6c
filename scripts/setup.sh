#!/usr/bin/env bash
# One-step set-up on a fresh Debian bookworm machine: install every dependency from
# Debian's packages (no PyPI), then configure and build the native engine in build/.
# Idempotent: packages already present are not fetched again; the build is incremental.
set -euo pipefail
cd "$(dirname "$0")/.."

PACKAGES=(
  cmake g++ make libeigen3-dev pybind11-dev libboost-dev python3-dev python3-pybind11
  python3-numpy python3-scipy python3-matplotlib python3-pytest python3-tqdm
  python3-distributed python3-vtk9 yade lammps openmpi-bin
)
missing=()
for p in "${PACKAGES[@]}"; do
  dpkg-query -W -f='${Status}' "$p" 2>/dev/null | grep -q "install ok installed" || missing+=("$p")
done
if [ ${#missing[@]} -gt 0 ]; then
  echo "setup: installing ${missing[*]}"
  SUDO=""; [ "$(id -u)" -eq 0 ] || SUDO="sudo"
  $SUDO apt-get update -q
  DEBIAN_FRONTEND=noninteractive $SUDO apt-get install -y -q --no-install-recommends "${missing[@]}"
fi

# Portable by default (baseline x86-64, the pair kernel chosen at run time for AVX-512/AVX2/SSE2:
# README, Performance); add -DDRUMDEM_NATIVE_ARCH=ON for a build for this CPU only.
cmake -S . -B build -DCMAKE_BUILD_TYPE=Release -DPython_EXECUTABLE=/usr/bin/python3 > build.log 2>&1 \
  || { cat build.log; exit 1; }
cmake --build build -j "$(nproc)" >> build.log 2>&1 || { tail -50 build.log; exit 1; }
echo "setup: built $(ls python/drumdem/_drumdem*.so)"

# `import drumdem` from /usr/bin/python3 in any directory (notebooks, scripts; docs/api.md):
# a drumdem.pth in Debian's site directory for local packages names this checkout's python/.
# Rewritten only when it names another folder (idempotent); the last checkout set up wins.
SITE=$(/usr/bin/python3 -c "import site; d = site.getsitepackages(); print(next((p for p in d if p.startswith('/usr/local/')), d[0]))")
WANT="$(pwd -P)/python"
if [ "$(cat "$SITE/drumdem.pth" 2>/dev/null)" != "$WANT" ]; then
  SUDO=""; [ "$(id -u)" -eq 0 ] || SUDO="sudo"
  $SUDO mkdir -p "$SITE"
  printf '%s\n' "$WANT" | $SUDO tee "$SITE/drumdem.pth" > /dev/null
fi
got=$(cd / && /usr/bin/python3 -I -c 'import drumdem, os; print(os.path.dirname(drumdem.__file__))') \
  || { echo "setup: import drumdem fails from /usr/bin/python3 ($SITE/drumdem.pth)"; exit 1; }
echo "setup: import drumdem -> $got"
