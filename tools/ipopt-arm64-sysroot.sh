#!/bin/sh
# Build a sysroot with Debian's arm64 Ipopt for cross-compiling a generated controller.
#
#   tools/ipopt-arm64-sysroot.sh SYSROOT [CACHE]
#
# Debian's arm64 Ipopt cannot be installed next to the native one (coinor-libipopt is not
# Multi-Arch: apt would remove the native packages), so this unpacks the .debs instead:
# `apt-get download` of coinor-libipopt1v5, coinor-libipopt-dev and the runtime dependency
# closure of coinor-libipopt1v5 (libc6, libstdc++6, libmumps-seq, liblapack3, libblas3,
# libgfortran5, ... as apt's solver picks them), then `dpkg -x` of each into SYSROOT.
# apt runs with its own state under CACHE (default SYSROOT.cache): the machine's dpkg/apt
# configuration is not changed (no `dpkg --add-architecture`), and no root is needed
# for the download itself. Idempotent: a complete SYSROOT is not downloaded again (its
# flags and pkg-config are rewritten, so a moved SYSROOT works after a rerun).
#
# Afterwards (printed at the end, also in SYSROOT/ipopt-flags.mk):
#   make -C OUT CC=aarch64-linux-gnu-gcc AR=aarch64-linux-gnu-ar \
#     IPOPT_CFLAGS="-I$SYSROOT/usr/include/coin -DHAVE_CSTDDEF" \
#     IPOPT_LIBS="-L$SYSROOT/usr/lib -Wl,-rpath-link,$SYSROOT/usr/lib:... -lipopt"
#   qemu-aarch64 -L SYSROOT OUT/<name>_demo x0 steps
# or PKG_CONFIG=SYSROOT/pkg-config (a wrapper with PKG_CONFIG_SYSROOT_DIR) instead of IPOPT_*.
set -eu
ARCH=${ARCH:-arm64}
TRIPLET=${TRIPLET:-aarch64-linux-gnu}
[ $# -ge 1 ] || { echo "usage: $0 SYSROOT [CACHE]" >&2; exit 2; }
mkdir -p "$1"
SYSROOT=$(cd "$1" && pwd -P)
CACHE=${2:-$SYSROOT.cache}
mkdir -p "$CACHE"
CACHE=$(cd "$CACHE" && pwd -P)
L=$SYSROOT/usr/lib/$TRIPLET
if [ ! -f "$SYSROOT/.complete" ]; then   # else only the flags and pkg-config are rewritten
for tool in apt-get dpkg-deb; do
  command -v $tool >/dev/null || { echo "error: $tool not found (needs Debian/Ubuntu)" >&2; exit 1; }
done

# apt with a private state: only $ARCH package lists, an empty "installed" database
mkdir -p "$CACHE/lists/partial" "$CACHE/archives/partial" "$CACHE/debs"
APT="-o Dir::State::Lists=$CACHE/lists -o Dir::Cache=$CACHE -o Dir::Cache::archives=$CACHE/archives
 -o Dir::State::status=/dev/null -o APT::Architecture=$ARCH -o APT::Architectures::=$ARCH
 -o Debug::NoLocking=1 -o APT::Sandbox::User=$(id -un)"
# shellcheck disable=SC2086
ls "$CACHE/lists/"*_Packages* >/dev/null 2>&1 || apt-get -q $APT update >&2
# the runtime closure of libipopt, as apt's solver resolves it on an empty system
# shellcheck disable=SC2086
PKGS=$(apt-get -s -q $APT --no-install-recommends install coinor-libipopt1v5 libc6 \
       | awk '$1 == "Inst" {print $2}')
[ -n "$PKGS" ] || { echo "error: apt could not resolve coinor-libipopt1v5 for $ARCH" >&2; exit 1; }
PKGS="$PKGS coinor-libipopt-dev"   # headers, libipopt.so, ipopt.pc (not its -dev dependencies)
echo "sysroot packages ($ARCH): $PKGS" >&2
# shellcheck disable=SC2086
(cd "$CACHE/debs" && rm -f ./*.deb && apt-get -q $APT download $(for p in $PKGS; do echo "$p:$ARCH"; done) >&2)
for deb in "$CACHE/debs/"*.deb; do
  dpkg-deb -x "$deb" "$SYSROOT"
done

# what dpkg's maintainer scripts would have done: the BLAS/LAPACK alternatives
for lib in blas/libblas.so.3 lapack/liblapack.so.3; do
  if [ -e "$L/$lib" ] && [ ! -e "$L/${lib#*/}" ]; then ln -s "$lib" "$L/${lib#*/}"; fi
done
# absolute symlinks would point into the build machine's / when the host linker follows them
find "$SYSROOT" -type l | while read -r link; do
  target=$(readlink "$link")
  case "$target" in /*) ln -sfn "$SYSROOT$target" "$link" ;; esac
done
# Debian installs libipopt (not Multi-Arch) into /usr/lib, its dependencies into /usr/lib/$TRIPLET
[ -e "$SYSROOT/usr/lib/libipopt.so" ] || { echo "error: no libipopt.so after unpacking" >&2; exit 1; }

touch "$SYSROOT/.complete"
fi

# a pkg-config for the sysroot (use as PKG_CONFIG=$SYSROOT/pkg-config)
cat > "$SYSROOT/pkg-config" <<WRAP
#!/bin/sh
PKG_CONFIG_SYSROOT_DIR='$SYSROOT' PKG_CONFIG_LIBDIR='$SYSROOT/usr/lib/pkgconfig:$L/pkgconfig:$SYSROOT/usr/share/pkgconfig' exec pkg-config "\$@"
WRAP
chmod +x "$SYSROOT/pkg-config"
RPATH_LINK="$SYSROOT/usr/lib:$L:$SYSROOT/lib/$TRIPLET"
cat > "$SYSROOT/ipopt-flags.mk" <<FLAGS
IPOPT_CFLAGS=-I$SYSROOT/usr/include/coin -DHAVE_CSTDDEF
IPOPT_LIBS=-L$SYSROOT/usr/lib -Wl,-rpath-link,$RPATH_LINK -lipopt
FLAGS
cat "$SYSROOT/ipopt-flags.mk"
