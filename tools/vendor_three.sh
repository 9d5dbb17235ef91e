#!/usr/bin/env bash
# Rebuild the console's vendored three.js (magtwin/console/static/vendor/three-subset.min.js, MIT) from the npm
# registry: only the classes the page uses (tools/three_subset_entry.js), bundled and minified by esbuild. The
# console never fetches anything at run time; this is the one step that does, run by a developer who changes the
# page's use of three.js or the pinned version below.
set -euo pipefail
THREE_VERSION=0.188.0
ESBUILD_VERSION=0.25.12
here="$(cd "$(dirname "$0")/.." && pwd)"
work="$(mktemp -d)"
trap 'rm -rf "$work"' EXIT
cd "$work"
npm init -y >/dev/null
npm install --no-audit --no-fund "three@$THREE_VERSION" "esbuild@$ESBUILD_VERSION" >/dev/null
cp "$here/tools/three_subset_entry.js" entry.js
npx esbuild entry.js --bundle --format=esm --minify --legal-comments=eof \
  --outfile="$here/magtwin/console/static/vendor/three-subset.min.js"
cp node_modules/three/LICENSE "$here/magtwin/console/static/vendor/three-LICENSE.txt"
echo "three.js $THREE_VERSION vendored"
