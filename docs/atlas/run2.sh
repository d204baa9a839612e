#!/bin/sh
# The rest of the atlas after coulomb-alpha (run.sh, stopped after its first map): from a snapshot of the
# committed code with --seeds; the noisy zero-shot maps with one seed a cell.
cd /work/wt/atlas
export PYTHONPATH=/tmp/atlas-src2 MUJOCO_GL=egl
. /work/main/.venv/bin/activate
while kill -0 9690 2>/dev/null; do sleep 5; done
echo "=== coulomb-alpha (run.sh) ended $(date -u +%FT%TZ)"
L=nl-mimo-fel,mimo-fel,ilc,direct-inverse
for SPEC in "tool-alpha" "delay-alpha" "zero-shot-tool-alpha" "encoder-noise" "lag-jitter" "zero-shot-coulomb-alpha" "zero-shot-delay-alpha" "zero-shot-encoder-noise --seeds 1" "zero-shot-lag-jitter --seeds 1"; do
  echo "=== $SPEC start $(date -u +%FT%TZ) $(uptime)"
  /usr/bin/time -v python /tmp/atlas-src2/scripts/atlas.py $SPEC --size medium --learners $L --out logs/atlas $RESUME
  echo "=== $SPEC end rc=$? $(date -u +%FT%TZ) $(uptime)"
done
echo "=== all done $(date -u +%FT%TZ)"
