#!/usr/bin/env bash
# Remakes the documentation's screenshots from the real window under Xvfb:
# scene.png, frame.png and review.png of the bundled crate sample, and project.png of a
# project holding copies of both samples and a crate not yet annotated.
# Needs Xvfb (Debian: xvfb) and, without a GPU, Mesa's lavapipe (.ci/install-system-packages).
# `--screenshot` waits until the view is ready (the drift analysis or review included),
# saves the window's pixels and closes.
set -euo pipefail
cd "$(dirname "$0")/../.."
# KPA names another build of kpa to use (a debug build draws the same pixels, slower,
# and its frame times in the bars say so).
if [ -z "${KPA:-}" ]; then
    cargo build --release
fi
kpa=${KPA:-target/release/kpa}
out=assets/screenshots

# A settings folder of its own, so that the user's recent folders and project stay as
# they are.
settings=$(mktemp -d)
scratch=$(mktemp -d)
project=$scratch/recordings
mkdir "$project"
Xvfb :99 -screen 0 1600x1000x24 &
xvfb=$!
trap 'kill "$xvfb"; rm -rf "$scratch" "$settings"' EXIT
export KPA_CONFIG_DIR=$settings DISPLAY=:99
sleep 1

for tab in scene frame review; do
    "$kpa" sample_sequences/crate-mesh --screenshot "$out/$tab.png" --tab "$tab"
done

cp -r sample_sequences/crate-mesh sample_sequences/gas-can-surfels "$project/"
cp -r sample_sequences/crate-mesh "$project/crate-not-started"
rm -rf "$project"/*/labels "$project/crate-not-started/annotation.json"
"$kpa" "$project" --screenshot "$out/project.png"
