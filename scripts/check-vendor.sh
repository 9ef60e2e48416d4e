#!/usr/bin/env bash
# Checks that vendor/iceoryx2 is iceoryx2 0.10.0 exactly as published on
# crates.io (checksum below, the one crates.io's index lists) plus
# vendor/iceoryx2-0.10.0-inline-chunk-state.patch, and nothing else.
# Part of scripts/test.sh. Needs curl, tar, patch and diff.
set -euo pipefail
cd "$(dirname "$0")/.."

crate=iceoryx2
version=0.10.0
sha256=52eeb56858fe88b5e65fa4ee01e3d8f923b16160e8e6dabc1dbdbf0ae5a175c6
patch_file="$PWD/vendor/iceoryx2-0.10.0-inline-chunk-state.patch"

work=$(mktemp -d)
trap 'rm -rf "$work"' EXIT
# The release from cargo's download cache if an earlier build fetched it,
# else from crates.io; either way it must have the index's checksum.
cached=$(ls "${CARGO_HOME:-$HOME/.cargo}"/registry/cache/*/"$crate-$version.crate" 2>/dev/null | head -n 1 || true)
if [ -n "$cached" ]; then
    cp "$cached" "$work/crate.tar.gz"
else
    curl -fsSL --retry 3 --max-time 120 -o "$work/crate.tar.gz" \
        "https://static.crates.io/crates/$crate/$version/download"
fi
echo "$sha256  $work/crate.tar.gz" | sha256sum --check --quiet -
tar -xzf "$work/crate.tar.gz" -C "$work"
upstream="$work/$crate-$version"
# What cargo's registry copy has and a vendored copy does not need.
rm -f "$upstream/.cargo_vcs_info.json" "$upstream/.cargo-ok"
(cd "$upstream" && patch --quiet -p1 < "$patch_file")
if ! diff -r "$upstream" vendor/iceoryx2 > "$work/diff"; then
    echo "error: vendor/iceoryx2 is not $crate $version + $(basename "$patch_file"):" >&2
    cat "$work/diff" >&2
    exit 1
fi
echo "vendor/iceoryx2 = $crate $version (sha256 $sha256) + $(basename "$patch_file")"
