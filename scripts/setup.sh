#!/usr/bin/env bash
# Installs what ZeroScene needs to build, run and test, and nothing that is already there.
# Idempotent: every step checks the installed version first, so a second run takes seconds.
# Reaches only the package registries (Debian, crates.io, npm, PyPI). Run as root (or with sudo available).
#
#   scripts/setup.sh            # everything (toolchains, browser, lavapipe, npm test deps, models)
#   scripts/setup.sh --no-tests # skip the npm packages and the MuJoCo venv used only by tests
set -euo pipefail

ROOT="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
WASM_BINDGEN_VERSION="0.2.130"   # must equal the pinned wasm-bindgen crate version in Cargo.toml
WITH_TESTS=1
for arg in "$@"; do
  case "$arg" in
    --no-tests) WITH_TESTS=0 ;;
    *) echo "setup: unknown argument $arg" >&2; exit 2 ;;
  esac
done

log() { printf '[setup] %s\n' "$*" >&2; }
SUDO=""
if [ "$(id -u)" != 0 ]; then SUDO="sudo"; fi

# --- 1. Debian packages -------------------------------------------------------------------------
# postgresql: the shared-jobs tests start a PostgreSQL server of their own (tests/common/shared.rs).
APT_PKGS=(chromium chromium-driver mesa-vulkan-drivers libvulkan1 binaryen pkg-config ca-certificates curl postgresql)
need_wasm_std=1
if command -v rustup >/dev/null 2>&1 && rustup target list --installed 2>/dev/null | grep -qx wasm32-unknown-unknown; then
  need_wasm_std=0
fi
if [ "$need_wasm_std" = 1 ]; then
  # Debian's rustc-web ships the std sources needed for -Zbuild-std;
  # rust-web-clippy is clippy for that same rustc (`cargo xtask lint` checks the frontend with it).
  APT_PKGS+=(rustc-web cargo-web rust-web-src rust-web-clippy lld-19)
fi
if ! command -v cargo >/dev/null 2>&1; then
  APT_PKGS+=(rustc-web cargo-web rust-web-src rust-web-clippy lld-19)
fi
if ! command -v node >/dev/null 2>&1 || ! command -v npm >/dev/null 2>&1; then
  APT_PKGS+=(nodejs npm)
fi
missing=()
for p in "${APT_PKGS[@]}"; do
  if ! dpkg-query -W -f='${Status}' "$p" 2>/dev/null | grep -q "install ok installed"; then missing+=("$p"); fi
done
if [ "${#missing[@]}" -gt 0 ]; then
  log "apt-get install ${missing[*]}"
  $SUDO apt-get update -qq
  DEBIAN_FRONTEND=noninteractive $SUDO apt-get install -y -qq --no-install-recommends "${missing[@]}" >/dev/null
else
  log "Debian packages present"
fi

if ! command -v cargo >/dev/null 2>&1; then
  # No rustup toolchain: Debian's rustc-web is a complete native toolchain too.
  export PATH="/usr/bin:$PATH"
fi

# --- 2. wasm-bindgen-cli (pinned to the crate version) -------------------------------------------
WB="$HOME/.cargo/bin/wasm-bindgen"
have_wb=""
if [ -x "$WB" ]; then have_wb="$("$WB" --version 2>/dev/null | awk '{print $2}')"; fi
if [ "$have_wb" != "$WASM_BINDGEN_VERSION" ] && command -v wasm-bindgen >/dev/null 2>&1; then
  other="$(wasm-bindgen --version 2>/dev/null | awk '{print $2}')"
  if [ "$other" = "$WASM_BINDGEN_VERSION" ]; then have_wb="$other"; fi
fi
if [ "$have_wb" != "$WASM_BINDGEN_VERSION" ]; then
  log "cargo install wasm-bindgen-cli $WASM_BINDGEN_VERSION (about 8 minutes on 2 cores)"
  # No --locked: one locked dependency is not served by the registry reachable here.
  cargo install wasm-bindgen-cli --version "$WASM_BINDGEN_VERSION" --quiet
else
  log "wasm-bindgen-cli $WASM_BINDGEN_VERSION present"
fi

# --- 3. npm packages for tests (validator, three.js, playwright-core; never a downloaded browser) -
npm_install() {
  local dir="$1"
  [ -f "$dir/package.json" ] || return 0
  local stamp="$dir/node_modules/.zeroscene-lock-sha256"
  local want
  want="$(sha256sum "$dir/package-lock.json" 2>/dev/null | awk '{print $1}')"
  if [ -n "$want" ] && [ -f "$stamp" ] && [ "$(cat "$stamp")" = "$want" ]; then
    log "npm packages in ${dir#$ROOT/} up to date"
    return 0
  fi
  log "npm ci in ${dir#$ROOT/}"
  (cd "$dir" && PLAYWRIGHT_SKIP_BROWSER_DOWNLOAD=1 npm ci --no-audit --no-fund --loglevel=error >/dev/null)
  if [ -n "$want" ]; then echo "$want" > "$stamp"; fi
}
if [ "$WITH_TESTS" = 1 ]; then
  for d in "$ROOT"/tests/js "$ROOT"/tests/browser; do npm_install "$d"; done
fi

# --- 3b. MuJoCo (PyPI) for the simulator-export test, in a venv inside the repo's target dir -----
# backend/tests/sim_export.rs runs target/py/bin/python (or $ZEROSCENE_PYTHON) with `import mujoco`.
MUJOCO_VERSION="3.3.7"   # manylinux wheels for CPython 3.8-3.13 (x86_64, aarch64)
if [ "$WITH_TESTS" = 1 ]; then
  VENV="$ROOT/target/py"
  have_mj="$("$VENV/bin/python" -c 'import mujoco; print(mujoco.__version__)' 2>/dev/null || true)"
  if [ "$have_mj" != "$MUJOCO_VERSION" ]; then
    if ! python3 -c 'import venv, ensurepip' >/dev/null 2>&1; then
      log "apt-get install python3-venv"
      $SUDO apt-get update -qq
      DEBIAN_FRONTEND=noninteractive $SUDO apt-get install -y -qq --no-install-recommends python3-venv >/dev/null
    fi
    log "venv $VENV with mujoco $MUJOCO_VERSION (PyPI)"
    [ -x "$VENV/bin/pip" ] || python3 -m venv "$VENV"
    "$VENV/bin/pip" install --quiet --disable-pip-version-check "mujoco==$MUJOCO_VERSION"
  else
    log "mujoco $MUJOCO_VERSION present in ${VENV#$ROOT/}"
  fi
fi

# --- 4. ONNX Runtime and the ISNet weights (into the data dir, outside git) ----------------------
if [ -x "$ROOT/scripts/install_models.sh" ]; then
  "$ROOT/scripts/install_models.sh"
elif [ -f "$ROOT/scripts/install_models.sh" ]; then
  bash "$ROOT/scripts/install_models.sh"
fi
log "done"
