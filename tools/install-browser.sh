#!/usr/bin/env bash
# install-browser.sh
#
# Soft install of the headless Chromium that tests/bench/test_report_html.py
# loads report.html in (Debian/Ubuntu package chromium-headless-shell, about 17
# packages with its libraries). Called by `make test` before pytest, so that CI
# runs the browser test rather than skipping it.
#
# Never fails: already installed -> nothing (a PATH look-up, no apt-get);
# not root (and no password-less sudo) or no apt-get -> one line saying so,
# and the browser test skips with its reason. Exit status 0 always.
# Set INSTALL_BROWSER=0 to skip the step.
set -u

PKG=chromium-headless-shell
say() { echo "install-browser: $*" >&2; }

[ "${INSTALL_BROWSER:-1}" = 0 ] && exit 0
for b in chromium-headless-shell /usr/lib/chromium/chromium-headless-shell chromium chromium-browser; do
    command -v "$b" >/dev/null 2>&1 && exit 0
done

as_root() {
    if [ "$(id -u)" = 0 ]; then "$@"
    elif command -v sudo >/dev/null 2>&1 && sudo -n true 2>/dev/null; then sudo -n "$@"
    else return 1
    fi
}

if ! command -v apt-get >/dev/null 2>&1; then
    say "no apt-get: $PKG not installed (the headless-browser test will skip)"; exit 0
fi
if ! as_root true; then
    say "not root and no password-less sudo: $PKG not installed (the headless-browser test will skip)"; exit 0
fi
log="$(mktemp)"
say "installing $PKG (apt-get)"
if ! as_root env DEBIAN_FRONTEND=noninteractive apt-get install -y -qq --no-install-recommends "$PKG" >"$log" 2>&1; then
    # the package lists may be missing or stale (a fresh container): once more after an update
    if ! { as_root apt-get update -qq && as_root env DEBIAN_FRONTEND=noninteractive \
            apt-get install -y -qq --no-install-recommends "$PKG"; } >>"$log" 2>&1; then
        say "apt-get could not install $PKG: $(tail -n 1 "$log") (the headless-browser test will skip)"
    fi
fi
rm -f "$log"
exit 0
