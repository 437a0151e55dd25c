#!/usr/bin/env bash
# Builds AriaCoda (libAria.a) and AMRISim from the pristine tarballs in the
# third-party folder, applying the gcc-12 build fixes listed in its README.md
# by sed (nothing patched is committed). Output is cached per tarball hash.
#   scripts/build_third_party.sh        prints the cache dir (ARIA root = <dir>/AriaCoda,
#                                       simulator = <dir>/AMRISim/AMRISim)
# Environment: NMPC_THIRD_PARTY (required: the folder with AriaCoda-<commit>.tar.gz and
# AMRISim-<commit>.tar.gz, `git archive --prefix=AriaCoda/` / `--prefix=AMRISim/` of the
# upstream repositories; the README's "AriaCoda and AMRISim" says which commits),
# NMPC_THIRD_PARTY_CACHE (default ${XDG_CACHE_HOME:-$HOME/.cache}/nmpcd-third-party).
set -euo pipefail

tp="${NMPC_THIRD_PARTY:-}"
if [ -z "$tp" ]; then
  echo "build_third_party: NMPC_THIRD_PARTY is not set: set it to the folder holding" \
       "AriaCoda-*.tar.gz and AMRISim-*.tar.gz (see the README, \"AriaCoda and AMRISim\")" >&2
  exit 2
fi
aria_tgz=$(ls "$tp"/AriaCoda-*.tar.gz 2>/dev/null | head -1 || true)
sim_tgz=$(ls "$tp"/AMRISim-*.tar.gz 2>/dev/null | head -1 || true)
if [ -z "$aria_tgz" ] || [ -z "$sim_tgz" ]; then
  echo "build_third_party: NMPC_THIRD_PARTY='$tp' has no AriaCoda-*.tar.gz / AMRISim-*.tar.gz" \
       "(see the README, \"AriaCoda and AMRISim\")" >&2
  exit 2
fi

recipe=1  # bump when the build steps below change (the cache is keyed by tarballs + recipe)
key=$( (cat "$aria_tgz" "$sim_tgz"; echo "recipe $recipe") | sha256sum | cut -c1-16)
cache="${NMPC_THIRD_PARTY_CACHE:-${XDG_CACHE_HOME:-$HOME/.cache}/nmpcd-third-party}/$key"
log() { echo "build_third_party: $*" >&2; }

if [ -f "$cache/.done" ]; then
  log "cached in $cache"
  echo "$cache"; exit 0
fi
# An interrupted build resumes in $cache.tmp (make is incremental; the fixes below are idempotent).
mkdir -p "$cache.tmp"
[ -d "$cache.tmp/AriaCoda" ] || tar xzf "$aria_tgz" -C "$cache.tmp"
[ -d "$cache.tmp/AMRISim" ] || tar xzf "$sim_tgz" -C "$cache.tmp"

log "AriaCoda: make -j2 lib/libAria.a"
make -C "$cache.tmp/AriaCoda" -j2 lib/libAria.a >"$cache.tmp/aria-build.log" 2>&1 \
  || { tail -30 "$cache.tmp/aria-build.log" >&2; exit 1; }

sim="$cache.tmp/AMRISim"
# Fix 1: gui.c divides by an undeclared `i`; the measured real interval `r` is meant.
sed -i 's|( (s/i) \* 0.20 )|( (s/r) * 0.20 )|' "$sim/stage/src/gui.c"
grep -q '(s/r) \* 0.20' "$sim/stage/src/gui.c" || { log "gui.c fix did not apply"; exit 1; }
# Fix 2: config.h defines no PACKAGE_VERSION / PACKAGE_NAME (AC_INIT values below).
grep -q 'define PACKAGE_VERSION "2.0.0a-amr13"' "$sim/stage/src/gui_menus.c" ||
  sed -i '0,/^#ifndef PACKAGE_VERSION/s//#ifndef PACKAGE_NAME\n# define PACKAGE_NAME "stage"\n#endif\n#ifndef PACKAGE_VERSION\n# define PACKAGE_VERSION "2.0.0a-amr13"\n#endif\n#ifndef PACKAGE_VERSION/' \
  "$sim/stage/src/gui_menus.c"
grep -q 'define PACKAGE_VERSION "2.0.0a-amr13"' "$sim/stage/src/gui_menus.c" || { log "gui_menus.c fix did not apply"; exit 1; }

export ARIA="$cache.tmp/AriaCoda" AMRISIM_INCLUDE_ROS1=no  # (AMRISIM_RELEASE would rebuild libAria with -flto, and its quoting breaks make)
# Fix 3: stage's configure must run once, serially, before the parallel build.
log "AMRISim: stage configure (serial)"
make -C "$sim" stageconf >"$cache.tmp/amrisim-build.log" 2>&1 \
  || { tail -30 "$cache.tmp/amrisim-build.log" >&2; exit 1; }
log "AMRISim: make -j2 AMRISim"
make -C "$sim" -j2 AMRISim >>"$cache.tmp/amrisim-build.log" 2>&1 \
  || { tail -30 "$cache.tmp/amrisim-build.log" >&2; exit 1; }
[ -x "$sim/AMRISim" ] || { log "no AMRISim binary"; exit 1; }

# The cached ARIA root is referenced by absolute path, so build in place and rename
# only the top folder: libAria.a carries no absolute paths, AMRISim is a static link.
touch "$cache.tmp/.done"
rm -rf "$cache"; mv "$cache.tmp" "$cache"
log "built in $cache"
echo "$cache"
