#!/usr/bin/env bash
# The two set-up commands of the README:
#   ./dev.sh run    install what is missing, build the app and the server, serve http://127.0.0.1:8080
#   ./dev.sh test   install what is missing, run every test
set -euo pipefail
cd "$(dirname "${BASH_SOURCE[0]}")"
cmd="${1:-}"
shift || true
case "$cmd" in
  run)  scripts/setup.sh --no-tests; exec cargo xtask run "$@" ;;
  test) scripts/setup.sh;            exec cargo xtask test "$@" ;;
  *) echo "usage: ./dev.sh run|test [ARGS..]" >&2; exit 2 ;;
esac
