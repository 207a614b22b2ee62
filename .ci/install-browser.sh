#!/usr/bin/env bash
# The browser of the viewer's end-to-end tests (tests/e2e): Debian's chromium, driven by Playwright
# through its executable path (no browser download). Installed with apt-get when missing, only as
# root or under CI=true; otherwise the tests skip with the reason (under CI=true they fail).
set -euo pipefail
if command -v chromium >/dev/null 2>&1 || [ -n "${HJBPLAN_CHROMIUM:-}" ]; then
    exit 0
fi
if [ "$(id -u)" = "0" ] || [ "${CI:-}" = "true" ]; then
    SUDO=""
    [ "$(id -u)" = "0" ] || SUDO="sudo"
    $SUDO apt-get update -qq
    DEBIAN_FRONTEND=noninteractive $SUDO apt-get install -y -qq chromium >/dev/null
    command -v chromium >/dev/null
else
    echo "install-browser: chromium missing and not root; the browser tests will be skipped" >&2
fi
