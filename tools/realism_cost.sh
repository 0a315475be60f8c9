#!/bin/sh
# What each part of the realism preset costs: the marginal CPU time per sample of
# scenes/pretrain.toml and of variants with one part turned off, as (CPU(16 samples) -
# CPU(4 samples)) / 12, so start-up (adapter, pipelines, the model pool) cancels. CPU time,
# not wall time, so that other work on the machine changes the figures less.
#
#   tools/realism_cost.sh [SYNTH_BINARY]     (default target/release/synth)
set -eu
synth=${1:-target/release/synth}
base=scenes/pretrain.toml
work=$(mktemp -d)
trap 'rm -rf "$work"' EXIT

variant() { # name, then a python expression turning the scene text `s` into the variant
    python3 -c "import sys; s = open('$base').read(); open('$work/$1.toml', 'w').write($2)"
}
variant pretrain "s"
variant no-antialias "s.replace('antialias = 4', 'antialias = 1')"
variant no-ambient-occlusion "s.replace('ambient_occlusion = 0.7', 'ambient_occlusion = 0.0')"
variant no-shadows "s.replace('shadows = true', 'shadows = false')"
variant one-light "s.replace('lights = 2', 'lights = 1')"
variant uniform-environment "s.replace('environment = \"indoor\"', 'environment = \"uniform\"')"
variant lambert "s.replace('shading = \"pbr\"', 'shading = \"lambert\"')"
variant no-distractors "s[:s.index('[distractors]')] + s[s.index('[distractors]'):].replace('max = 3', 'max = 0', 1)"
variant no-room "s[:s.index('[environment]')] + s[s.index('[distractors]'):]"
variant no-rig "''.join(l for l in s.splitlines(True) if not l.split('=')[0].strip() in ('environment', 'environment_intensity', 'lights', 'fill_intensity', 'light_temperature_k', 'ambient_occlusion', 'ambient_occlusion_radius_m') or l.startswith('kind'))"

cpu_seconds() { # scene, n
    out="$work/out"
    rm -rf "$out"
    /usr/bin/time -f "%U %S" "$synth" generate --scene "$1" --n "$2" --out "$out" --quiet \
        2>&1 >/dev/null | tail -n 1 | awk '{ print $1 + $2 }'
}

echo "variant                 CPU s/sample"
for scene in "$work"/*.toml; do
    name=$(basename "$scene" .toml)
    a=$(cpu_seconds "$scene" 4)
    b=$(cpu_seconds "$scene" 16)
    echo "$name $a $b" | awk '{ printf "%-22s %8.3f\n", $1, ($3 - $2) / 12 }'
done
echo "load average: $(cut -d' ' -f1-3 /proc/loadavg)"
