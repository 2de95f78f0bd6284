#!/bin/bash
# A/B of training speed between two checkouts (each with its own .venv), alternating on one machine in
# one session: bench/ab_throughput.sh BEFORE_DIR AFTER_DIR [ROUNDS]; prints the median s/update of
# each side over all windows and their ratio: a refactor that claims no change in speed is checked by it.
set -eu
before=$1 after=$2 rounds=${3:-2}
out=$(mktemp -d)
for i in $(seq "$rounds"); do
  for side in before after; do
    dir=$before; [ "$side" = after ] && dir=$after
    (cd "$dir" && .venv/bin/python -W ignore bench/train_throughput.py --presets accel --threads 2 --updates 5 \
       --warmup 1 --repeats 3 --tracked --floor-repeats 1 --json "$out/$side-$i.json" > "$out/$side-$i.txt" 2>&1)
  done
done
python3 - "$out" <<'PY'
import glob, json, statistics as st, sys
res = {}
for f in sorted(glob.glob(f"{sys.argv[1]}/*.json")):
    res.setdefault(f.split("/")[-1].split("-")[0], []).extend(json.load(open(f))[0]["s_per_update"])
for side in ("before", "after"):
    v = res[side]
    print(f"{side}: median {st.median(v):.3f} s/update over {len(v)} windows [{min(v):.3f}-{max(v):.3f}]")
print(f"after / before: {st.median(res['after']) / st.median(res['before']):.3f}")
PY
