"""The default outputs, pinned: run at two commits and compare (the product and the lab apart).

Runs, on the CPU in float32 as a user would:
  1. the baseline walking 20 s at 0.3 m/s from rest (mean speed, lateral drift);
  2. the demo push: 150 N toward 90 deg at 3.05 s, 6.5 s (fell, recovery time, deviation);
  3. one evaluator trial of the default policy (380 N toward 180 deg at 3.05 s, from rest).
For each it writes the summary and the SHA-256 of the run's whole log (every leaf, in order),
so two commits' files say whether the outputs are the same bit for bit.

Usage (from the repository root of the commit to pin)::

    python lab/pin_defaults.py OUT.json [SECTION.KEY=VALUE ...]
    python lab/pin_defaults.py --compare A.json B.json

Overrides (``config.apply_overrides``, where the commit has it) change the baseline's
controller, e.g. ``wbc.leg_clear_m=null`` to run the baseline without the leg-clearance rows.
"""

import hashlib
import json
import sys


def _digest(tree):
    import jax
    import numpy as np

    h = hashlib.sha256()
    for x in jax.tree.leaves(tree):
        h.update(np.ascontiguousarray(np.asarray(x)).tobytes())
    return h.hexdigest()[:16]


def run(out_path, overrides=()):
    import jax.numpy as jnp
    import numpy as np

    from kangaroo_mjx import evaluate
    from kangaroo_mjx.envs.pushes import Pushes
    from kangaroo_mjx.envs.runners import ChunkRunner
    from kangaroo_mjx.envs.walking_sim import SimConfig, WalkingSim
    from kangaroo_mjx.evaluation.metrics import summarize
    from kangaroo_mjx.policy import DEFAULT_POLICY, Policy

    res = {}
    if overrides:
        from kangaroo_mjx import config

        sim = config.resolve("default", overrides).sim(mode="baseline")
    else:
        sim = WalkingSim(cfg=SimConfig(mode="baseline"))
    runner = ChunkRunner(sim, chunk_s=1.0)
    v = jnp.asarray([0.3, 0.0])
    for name, push, secs in (("walk_20s", [], 20.0), ("demo_push_150N", [(150.0, 90.0, 3.05)],
                                                      6.5)):
        _, lg, _ = runner.run(sim.reset(), secs, v, Pushes.make(push), label=name)
        s = summarize(lg, push, sim.cfg, v_ref_W=(0.3, 0.0))
        res[name] = dict(log_sha=_digest(lg), fell=s["fell"], fall_time_s=s["fall_time_s"],
                         mean_speed_mps=s["mean_speed_mps"], lateral_drift_m=s["lateral_drift_m"],
                         max_lateral_dev_m=s["max_lateral_dev_m"],
                         pushes=s["pushes"], final_base_W=np.asarray(lg.base_W[-1]).tolist())
        print(name, json.dumps(res[name]), flush=True)
    pol = Policy.load(DEFAULT_POLICY)
    rows = np.asarray([[380.0, 180.0, 3.05]])
    tr = evaluate.run_trials(rows, mode="rl", policy=pol, batch=1)
    res["policy_trial_380N"] = tr[0]
    print("policy_trial_380N", json.dumps(tr[0]), flush=True)
    with open(out_path, "w") as f:
        json.dump(res, f, indent=1)


def compare(a_path, b_path):
    a, b = (json.load(open(p)) for p in (a_path, b_path))
    for k in a:
        same = a[k] == b.get(k)
        print(f"{k}: {'identical' if same else 'DIFFERENT'}")
        if not same:
            for f in a[k]:
                if a[k][f] != b[k].get(f):
                    print(f"  {f}: {a[k][f]} -> {b[k].get(f)}")


if __name__ == "__main__":
    if sys.argv[1] == "--compare":
        compare(sys.argv[2], sys.argv[3])
    else:
        run(sys.argv[1], sys.argv[2:])
