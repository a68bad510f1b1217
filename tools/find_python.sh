#!/bin/sh
# SPDX-License-Identifier: GPL-3.0-or-later
# Print the first Python interpreter of version $1 (e.g. 3.13) that really runs and can make a venv;
# print nothing and exit 1 when there is none. A name on PATH is not enough: a pyenv shim for a
# version that is not selected refuses to run, so each candidate is tried.
version="$1"
major="${version%%.*}"
minor="${version#*.}"
probe="import sys, venv, ensurepip; assert sys.version_info[:2] == ($major, $minor)"

works() {
    "$@" -c "$probe" >/dev/null 2>&1
}

for candidate in \
    "$(command -v "python$version" 2>/dev/null)" \
    $(ls -d "${PYENV_ROOT:-$HOME/.pyenv}"/versions/"$version".*/bin/"python$version" 2>/dev/null | sort -rV) \
    "/usr/local/bin/python$version" "/usr/bin/python$version" "/opt/homebrew/bin/python$version" \
    "/Library/Frameworks/Python.framework/Versions/$version/bin/python$version" \
    "$(command -v python3 2>/dev/null)" "$(command -v python 2>/dev/null)"; do
    if [ -n "$candidate" ] && [ -x "$candidate" ] && works "$candidate"; then
        echo "$candidate"
        exit 0
    fi
done
# The Windows launcher.
if command -v py >/dev/null 2>&1 && works py "-$version"; then
    echo "py -$version"
    exit 0
fi
exit 1
