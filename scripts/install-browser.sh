#!/usr/bin/env bash
# Installs the headless browser that tests/console/test_browser.py drives: Debian's
# `chromium` package (/usr/bin/chromium), through apt-get, and only when no chromium is
# there yet -- so it is idempotent and costs nothing on a machine that has one.
#
# It never fails the command that calls it: when chromium cannot be installed (no
# apt-get, not root and no password-less sudo, no network) it says why on stderr and
# exits 0, and the browser test then skips with that reason, loudly, in pytest's summary.
# Set CDPR_CHROMIUM to use another Chromium binary instead.
set -u

have_chromium() {
  if [ -n "${CDPR_CHROMIUM:-}" ] && [ -x "${CDPR_CHROMIUM}" ]; then return 0; fi
  command -v chromium >/dev/null 2>&1 || [ -x /usr/bin/chromium ]
}

if have_chromium; then
  exit 0
fi
if ! command -v apt-get >/dev/null 2>&1; then
  echo "install-browser: chromium is missing and this machine has no apt-get: install Chromium" \
       "by hand (or set CDPR_CHROMIUM); the console's browser test will be skipped" >&2
  exit 0
fi
SUDO=""
if [ "$(id -u)" -ne 0 ]; then
  if command -v sudo >/dev/null 2>&1 && sudo -n true 2>/dev/null; then
    SUDO="sudo -n"
  else
    echo "install-browser: chromium is missing and installing it needs root (or password-less sudo);" \
         "run: sudo apt-get install chromium -- the console's browser test will be skipped" >&2
    exit 0
  fi
fi
echo "install-browser: installing Debian's chromium for the console's browser test ..." >&2
export DEBIAN_FRONTEND=noninteractive
if ! { $SUDO apt-get update -q >/dev/null && $SUDO apt-get install -y -q chromium >/dev/null; }; then
  echo "install-browser: apt-get could not install chromium (see above); the console's browser" \
       "test will be skipped" >&2
  exit 0
fi
if have_chromium; then
  echo "install-browser: $(chromium --version 2>/dev/null || echo chromium) installed" >&2
else
  echo "install-browser: apt-get ran but no chromium binary appeared; the browser test will be skipped" >&2
fi
exit 0
