#!/usr/bin/env bash
# Fetches the three real scans the tests use (issue 5 §4) from Debian's libcgal-demo package:
#   DEST/meshes/bunny00.off       (the Stanford bunny, a closed 37 706-vertex mesh)
#   DEST/points_3/kitten.xyz      (the kitten, 5 210 points with normals)
#   DEST/points_3/sphere_20k.xyz  (a unit sphere, 21 000 points, radial noise sigma 0.04 = 1.7 spacings)
# Idempotent: the .deb is downloaded once into a cache folder (apt-get download, no root needed);
# only these files are extracted from the package's data.tar.gz; files already in place (present and
# non-empty) are left alone, freshly extracted ones are checked against the expected sha256.
# Usage: tools/fetch_scan_data.sh [DEST]
#   DEST   data folder (default: $LFSRECON_SCAN_DATA, else /tmp/cgal/data) - what tests/test_scans reads
# Environment: LFSRECON_SCAN_CACHE  where the .deb is kept (default: /tmp/cgal)
set -euo pipefail

dest="${1:-${LFSRECON_SCAN_DATA:-/tmp/cgal/data}}"
cache="${LFSRECON_SCAN_CACHE:-/tmp/cgal}"
if [ "$dest" = "skip" ]; then
  echo "fetch_scan_data.sh: LFSRECON_SCAN_DATA=skip, nothing to do"
  exit 0
fi

# Member path in data.tar.gz -> sha256 of the libcgal-demo 5.5.1-2 (Debian 12) copy. Another
# package version may hold other bytes: a mismatch is reported, not fatal.
declare -A sums=(
  [data/meshes/bunny00.off]=ab651cb04955c161efaeb079035a1e5e1f0e0d1f816a2df67beaea68f393ff2b
  [data/points_3/kitten.xyz]=c66c20136d5b60438ae2cc19c401b2b7c8d61c302336b419834c4a3b5c1e9c19
  [data/points_3/sphere_20k.xyz]=d886bff22e21caebe602f950b679d29a04259009e80b94f45bb3fb8fe3bf3b1a
)

have_all=1
for member in "${!sums[@]}"; do
  [ -s "$dest/${member#data/}" ] || have_all=0
done
if [ "$have_all" = 1 ]; then
  echo "fetch_scan_data.sh: scans present in $dest"
  exit 0
fi

mkdir -p "$cache" "$dest"
deb="$(ls -1 "$cache"/libcgal-demo_*.deb 2>/dev/null | sort | tail -n 1 || true)"
if [ -z "$deb" ]; then
  command -v apt-get >/dev/null || { echo "fetch_scan_data.sh: apt-get not found (Debian/Ubuntu needed)" >&2; exit 1; }
  echo "fetch_scan_data.sh: downloading libcgal-demo into $cache"
  (cd "$cache" && apt-get download libcgal-demo) || {
    echo "fetch_scan_data.sh: 'apt-get download libcgal-demo' failed (run 'apt-get update' first?)" >&2
    exit 1
  }
  deb="$(ls -1 "$cache"/libcgal-demo_*.deb | sort | tail -n 1)"
fi

tmp="$(mktemp -d "${TMPDIR:-/tmp}/lfsrecon_scans.XXXXXX")"
trap 'rm -rf "$tmp"' EXIT
# The data archive has moved between package versions (libcgal-dev/ in 5.5, libcgal-demo/examples/
# elsewhere): take whichever data.tar.gz the package holds.
member="$(dpkg-deb -c "$deb" | awk '{print $NF}' | grep -m 1 -E '/data\.tar\.gz$' || true)"
if [ -z "$member" ]; then
  echo "fetch_scan_data.sh: no data.tar.gz inside $deb" >&2
  exit 1
fi
dpkg-deb --fsys-tarfile "$deb" | tar -x -C "$tmp" "$member"
tar -xzf "$tmp/${member#./}" -C "$tmp" "${!sums[@]}"
for m in "${!sums[@]}"; do
  mkdir -p "$(dirname "$dest/${m#data/}")"
  mv -f "$tmp/$m" "$dest/${m#data/}"
  got="$(sha256sum "$dest/${m#data/}" | cut -d' ' -f1)"
  [ "$got" = "${sums[$m]}" ] || echo "fetch_scan_data.sh: note: $m differs from the 5.5.1-2 copy (sha256 $got)" >&2
done
echo "fetch_scan_data.sh: scans extracted into $dest"
