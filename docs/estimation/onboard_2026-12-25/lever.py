"""The gate detections' error model of the onboard estimator, as a lever (an ad hoc record, kept as it
ran): vision_gatemap on the 18 flat *train* laps, one flight each, seed 0, for each (range fraction,
bearing) pair; prints the success count, mean gates and the median position RMS of the estimate.

    python docs/estimation/onboard_2026-12-25/lever.py 0.15 5
    python docs/estimation/onboard_2026-12-25/lever.py 0.4 5
    python docs/estimation/onboard_2026-12-25/lever.py 0.8 8      # kept as OnboardConfig's default

The flights take the estimator's settings from OnboardConfig's defaults, so the pair is set there for
this process (the only change); output: lever.txt beside this file.
"""

import dataclasses
import json
import sys
import tempfile

import bulletrace.estimation.onboard as onboard
from bulletrace.evaluation.fly import fly
from bulletrace.study.model_cards import resolve_checkpoint

frac, bearing = float(sys.argv[1]), float(sys.argv[2])
defaults = onboard.OnboardConfig()
onboard.OnboardConfig = lambda **kw: dataclasses.replace(defaults, range_frac=frac, bearing_deg=bearing,
                                                         **kw)
with tempfile.TemporaryDirectory() as out:
    s = fly(resolve_checkpoint("vision_gatemap"), out, laps=["train"], video=False, workers=1, echo=False,
            progress=False,
            state_source="onboard")
    rows = json.load(open(f"{out}/results.json"))["flights"]
ate = s["estimate_accuracy"]["train"]["ate_m"]
print(f"range_frac {frac} bearing {bearing} deg: success {sum(r['success'] for r in rows)}/{len(rows)}, "
      f"gates {sum(r['gates'] for r in rows) / len(rows):.2f}, median ATE {ate:.2f} m")
