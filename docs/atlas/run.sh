#!/bin/sh
# The atlas as run for docs/atlas.md: every map, 4 learners, medium size, from a snapshot of the committed code.
cd /work/wt/atlas
export PYTHONPATH=/tmp/atlas-src MUJOCO_GL=egl
. /work/main/.venv/bin/activate
L=nl-mimo-fel,mimo-fel,ilc,direct-inverse
for MAP in coulomb-alpha tool-alpha delay-alpha zero-shot-tool-alpha encoder-noise lag-jitter zero-shot-coulomb-alpha zero-shot-delay-alpha zero-shot-encoder-noise zero-shot-lag-jitter; do
  echo "=== $MAP start $(date -u +%FT%TZ) $(uptime)"
  /usr/bin/time -v python /tmp/atlas-src/scripts/atlas.py $MAP --size medium --learners $L --out logs/atlas $RESUME
  echo "=== $MAP end rc=$? $(date -u +%FT%TZ) $(uptime)"
done
echo "=== all done $(date -u +%FT%TZ)"
