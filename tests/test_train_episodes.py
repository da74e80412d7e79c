"""experiments.train_episodes: the per-method figures from hand-made episode ends, and its
usage errors."""

import pathlib

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from flax import struct

from experiments import train_episodes


def test_summary_counts_by_hand():
    # 4 episodes of at most 10 steps of 0.02 s: one survives, two fall (one also collides)
    r = dict(end_step=np.array([10, 3, 7, 5]), fell=np.array([False, True, True, False]),
             self_collision=np.array([False, False, True, True]),
             pushes=np.array([4.0, 1.0, 2.0, 1.0]), wall_s=1.5)
    s = train_episodes.summarize(r, n_steps=10, dt_step_s=0.02)
    assert s["episodes"] == 4 and s["survived"] == 1 and s["survival_rate"] == 0.25
    assert s["falls"] == 2 and s["self_collisions"] == 2 and s["pushes"] == 8
    assert s["falls_per_push"] == pytest.approx(2 / 8)
    assert s["mean_time_s"] == pytest.approx((10 + 3 + 7 + 5) / 4 * 0.02)


@pytest.mark.parametrize("argv, needle", [
    (["--episodes", "0"], "--episodes must be in [1, 100000]"),
    (["--seconds", "0"], "--seconds must be in [0.02, 600] s"),
    (["--methods", "baseline,foo"], "--methods entries must be among"),
    (["--bank", "/nonexistent/bank.npz"], "--bank: no such file"),
    (["--push-force", "400,200"], "--push-force: push_force_max_N must lie in [400.0, 5000.0]"),
    (["--push-force", "200"], "--push-force must be MIN_N,MAX_N"),
    (["--push-force=-5,200"], "--push-force: push_force_min_N must lie in [0.0, 5000.0]"),
    (["--policy", "rule", "--set", "rule.foo=1"], "rule has no field 'foo'"),
    (["--policy", "rule", "--set", "controller.swing_apex_m=0.9"],
     "swing_apex_m must lie in [0.0, 0.5]"),
    (["--episode-range", "5"], "--episode-range must be START:STOP"),
    (["--episode-range", "4:4"], "--episode-range needs 0 <= START < STOP"),
    (["--episodes", "8", "--episode-range", "4:9"], "runs past the --episodes set (0:8)"),
    (["--join", "a.json", "--merge", "b.json", "c.json"], "are separate commands"),
    (["--compare", "a.json", "b.json", "--merge", "b.json", "c.json"], "are separate commands"),
    (["--setup", "learn"], "--setup applies to --policy rule"),
    (["--names", "rule,p"], "--names names the two runs of --compare"),
])
def test_usage_errors(argv, needle, capsys):
    with pytest.raises(SystemExit) as e:
        train_episodes.main(argv)
    assert e.value.code == 2
    assert needle in capsys.readouterr().err


def test_the_rule_as_the_rl_method():
    """--policy rule: the capture-region rule, with the default setup asked for, on ``learn``
    (the default's controller and task with the step QP's timing, since the rule's nominal f
    and r cannot walk this robot in the default's paper mode) with the overrides, and the
    bank section main reads (the cpu preset's)."""
    from kangaroo_mjx import config
    from kangaroo_mjx.training.train import resolve_config

    r = train_episodes.load_method(pathlib.Path("rule"), ["rule.keep_out_x_m=0.3",
                                                          "controller.swing_apex_m=0.08"])
    assert r.cfg.keep_out_x_m == 0.3 and r.setup.controller.swing_apex_m == 0.08
    assert r.setup.planner == config.resolve().planner
    assert r.config["env"]["controller_mode"] == "parametrised_qp"
    assert config.resolve().env.controller_mode == "parametrised"
    assert r.setup.env.action_mode == "direct"
    assert r.setup == config.resolve("learn", ["rule.keep_out_x_m=0.3",
                                               "controller.swing_apex_m=0.08"])
    assert r.config["bank"] == resolve_config("cpu", [])["bank"]
    # --setup: the rule on another preset's controller, the overrides on top
    learn = train_episodes.load_method(pathlib.Path("rule"), ["env.push_curriculum=false"],
                                       "learn")
    assert learn.setup.planner == config.resolve("learn").planner
    assert learn.setup.env.dcm_error == "residual" and not learn.setup.env.push_curriculum


def test_paired_comparison_against_scipy_and_by_hand():
    from scipy.stats import wilcoxon
    base = np.array([1.0, 2.0, 3.0, 4.0, 5.0, 6.0])
    rl = np.array([1.5, 2.0, 2.5, 4.8, 5.004, 7.1])  # +0.5, 0, -0.5, +0.8, +0.004 (tie), +1.1
    c = train_episodes.paired(base, rl)
    assert (c["rl_longer"], c["rl_shorter"], c["same"]) == (3, 1, 2)
    assert c["mean_diff_s"] == pytest.approx((0.5 - 0.5 + 0.8 + 0.004 + 1.1) / 6)
    assert c["wilcoxon_p"] == pytest.approx(wilcoxon([0.5, -0.5, 0.8, 1.1]).pvalue)
    lo, hi = c["ci95_s"]
    assert min(rl - base) <= lo < c["mean_diff_s"] < hi <= max(rl - base)
    same = train_episodes.paired(base, base)
    assert same["same"] == 6 and same["wilcoxon_p"] == 1.0 and same["ci95_s"] == [0.0, 0.0]
    with pytest.raises(ValueError, match="same length"):
        train_episodes.paired(base, rl[:3])


class _Scripted:
    """An environment whose episodes follow a script: a contact from step ``contact`` on and a
    fall from step ``fall`` on (the key's first word picks the script), one push every 5 steps;
    ``done`` as PushRecoveryEnv's (a fall or a contact)."""

    SCRIPTS = ((3, 6), (4, 99), (99, 2), (99, 99))  # (contact step, fall step) of each episode

    def __init__(self):
        import types
        self.sim = types.SimpleNamespace(m=types.SimpleNamespace(nv=6), dt_s=0.001)
        self.cfg = types.SimpleNamespace(ticks_per_step=20)

    def reset(self, key):
        from brax.envs.base import State
        c, f = jnp.asarray(self.SCRIPTS)[key[1] % 4]
        ps = _Pipeline(k=jnp.int32(0), contact=c, fall=f, sim=_sim(False, False))
        return State(pipeline_state=ps, obs=jnp.zeros(25), reward=jnp.zeros(()),
                     done=jnp.zeros(()), metrics=dict(pushes=jnp.zeros(())), info={})

    def step(self, st, action):
        ps = st.pipeline_state
        k = ps.k + 1
        coll, fell = k >= ps.contact, k >= ps.fall
        ps = ps.replace(k=k, sim=_sim(coll, fell))
        return st.replace(pipeline_state=ps, done=(coll | fell).astype(jnp.float32),
                          metrics=dict(pushes=(k % 5 == 1).astype(jnp.float32)))


@struct.dataclass
class _Sim:  # the two flags of walking_sim.SimState that run_episodes reads
    self_collision: jax.Array
    fell: jax.Array


@struct.dataclass
class _Pipeline:  # the step counter, the script, the flags
    k: jax.Array
    contact: jax.Array
    fall: jax.Array
    sim: _Sim


def _sim(coll, fell):
    return _Sim(self_collision=jnp.asarray(coll), fell=jnp.asarray(fell))


@pytest.mark.parametrize("end_at, end, contact, fell", [
    ("done", [3, 4, 2, 10], [3, 4, 10, 10], [False, False, True, False]),
    ("fall", [6, 10, 2, 10], [3, 4, 10, 10], [True, False, True, False]),
])
def test_run_episodes_ends_at_done_or_fall(end_at, end, contact, fell):
    keys = jnp.stack([jnp.array([0, i], jnp.uint32) for i in range(4)])
    r = train_episodes.run_episodes(_Scripted(), lambda obs: jnp.zeros(3), keys, n_steps=10,
                                    chunk=4, end_at=end_at)
    assert r["end_step"].tolist() == end and r["contact_step"].tolist() == contact
    assert r["fell"].tolist() == fell
    s = train_episodes.summarize(r, n_steps=10, dt_step_s=0.02)
    if end_at == "fall":  # episode 0 touched at step 3 and fell at step 6
        assert s["contact_then_fell"] == 1 and s["contact_to_fall_s"] == pytest.approx(0.06)
    else:
        assert s["contact_then_fell"] == 0 and s["contact_to_fall_s"] is None
    with pytest.raises(ValueError, match="end_at must be 'done' or 'fall'"):
        train_episodes.run_episodes(_Scripted(), None, keys, 10, end_at="contact")


@pytest.mark.parametrize("end_at", ["done", "fall"])
def test_ended_episodes_leave_the_batch_and_every_episode_keeps_its_figures(end_at):
    """40 scripted episodes in chunks of 2 steps with batches of at least 4 lanes: with the
    compaction the batch shrinks (the batch sizes run_episodes reports) and every episode's
    figures are those of the run without it, which are the scripts' (the table of the test
    above, episode i running script i % 4)."""
    keys = jnp.stack([jnp.array([0, i], jnp.uint32) for i in range(40)])
    runs = {compact: train_episodes.run_episodes(_Scripted(), lambda obs: jnp.zeros(3), keys,
                                                 n_steps=10, chunk=2, end_at=end_at,
                                                 compact=compact, min_lanes=4)
            for compact in (False, True)}
    assert set(runs[False]["batch_sizes"]) == {40}
    assert runs[True]["batch_sizes"][0] == 40 and min(runs[True]["batch_sizes"]) < 40
    want = {"done": [3, 4, 2, 10], "fall": [6, 10, 2, 10]}[end_at]
    assert runs[True]["end_step"].tolist() == [want[i % 4] for i in range(40)]
    for k in train_episodes.EPISODE_FIELDS:
        np.testing.assert_array_equal(runs[True][k], runs[False][k], err_msg=k)


def test_compact_size():
    """Half full or less: the smallest min_lanes * 2^k holding the running episodes, never
    above the batch; more than half full, or at min_lanes: the batch as it is."""
    assert train_episodes.compact_size(600, 1000, 64) == 1000
    assert train_episodes.compact_size(500, 1000, 64) == 512
    assert train_episodes.compact_size(130, 512, 64) == 256
    assert train_episodes.compact_size(3, 512, 64) == 64
    assert train_episodes.compact_size(10, 64, 64) == 64
    assert train_episodes.compact_size(1, 40, 64) == 40


def _run(method, ends, **hdr):
    head = dict(commit="abc", episodes=len(ends), seconds=20.0, seed=0, end_at="done",
                bank=dict(file="bank.npz"), bank_entries=560,
                env=dict(push_force_min_N=200.0, push_force_max_N=400.0))
    head.update(hdr)
    return {**head, method: dict(end_time_s=list(ends))}


def test_merge_pairs_two_single_method_runs(tmp_path):
    """--merge: one result with both methods and the paired comparison of their end times (as
    paired() gives it); runs of different episodes are refused, naming the key."""
    import json

    base, rl = [1.0, 2.0, 3.0, 4.0], [1.5, 2.0, 2.0, 6.0]
    out = train_episodes.merge(_run("baseline", base, commit="b1"), _run("rl", rl))
    assert out["baseline"]["end_time_s"] == base and out["rl"]["end_time_s"] == rl
    assert out["paired"] == train_episodes.paired(base, rl)
    assert out["commit"] == "abc" and out["baseline_commit"] == "b1"
    # the baseline of a merged file: the commit its baseline ran at, not the merged file's
    again = train_episodes.merge(out, _run("rl", rl, commit="r2"))
    assert again["commit"] == "r2" and again["baseline_commit"] == "b1"
    with pytest.raises(ValueError, match="differ in seed"):
        train_episodes.merge(_run("baseline", base, seed=1), _run("rl", rl))
    with pytest.raises(ValueError, match="differ in env.push_force_max_N"):
        train_episodes.merge(_run("baseline", base, env=dict(push_force_min_N=200.0,
                                                              push_force_max_N=300.0)),
                             _run("rl", rl))
    env = dict(push_force_min_N=200.0, push_force_max_N=400.0, push_period_s=1.0)
    with pytest.raises(ValueError, match="differ in env.push_period_s"):
        train_episodes.merge(_run("baseline", base, env=env), _run("rl", rl))
    env = dict(push_force_min_N=200.0, push_force_max_N=400.0, w_dcm=1.0)  # a reward weight
    assert train_episodes.merge(_run("baseline", base, env=env), _run("rl", rl))["paired"]
    with pytest.raises(ValueError, match="the baseline file holds no baseline run"):
        train_episodes.merge(_run("rl", base), _run("rl", rl))
    fb, fr, fo = tmp_path / "b.json", tmp_path / "r.json", tmp_path / "o.json"
    fb.write_text(json.dumps(_run("baseline", base)))
    fr.write_text(json.dumps(_run("rl", rl)))
    assert train_episodes.main(["--merge", str(fb), str(fr), "--out", str(fo)]) == 0
    assert json.loads(fo.read_text())["paired"]["rl_longer"] == 2


def test_compare_pairs_two_runs_rl_methods(tmp_path):
    """--compare: two runs' rl methods under their names, B paired against A (as paired()
    gives it); runs of other episodes, or without an rl method, are refused."""
    import json

    a_ends, b_ends = [1.0, 2.0, 3.0, 4.0], [1.5, 2.0, 2.0, 6.0]
    a = _run("rl", a_ends, commit="c1", policy="rule")
    b = _run("rl", b_ends, commit="c2", policy="assets/policies/p")
    out = train_episodes.compare(a, b, ("rule", "p"))
    assert out["paired"] == train_episodes.paired(a_ends, b_ends)
    assert out["paired"]["rl_longer"] == 2 and out["paired"]["rl_shorter"] == 1
    assert out["rule"]["end_time_s"] == a_ends and out["rule"]["commit"] == "c1"
    assert out["p"]["policy"] == "assets/policies/p" and out["names"] == ["rule", "p"]
    with pytest.raises(ValueError, match="differ in seed"):
        train_episodes.compare(a, _run("rl", b_ends, seed=3))
    with pytest.raises(ValueError, match="the run B holds no rl method"):
        train_episodes.compare(a, _run("baseline", b_ends))
    with pytest.raises(ValueError, match="two different names"):
        train_episodes.compare(a, b, ("x", "x"))
    fa, fb, fo = tmp_path / "a.json", tmp_path / "b.json", tmp_path / "o.json"
    fa.write_text(json.dumps(a))
    fb.write_text(json.dumps(b))
    assert train_episodes.main(["--compare", str(fa), str(fb), "--names", "rule,p",
                                "--out", str(fo)]) == 0
    assert json.loads(fo.read_text())["paired"]["rl_longer"] == 2


def test_merge_usage_error(tmp_path, capsys):
    import json

    fb = tmp_path / "b.json"
    fb.write_text(json.dumps(_run("baseline", [1.0, 2.0])))
    with pytest.raises(SystemExit) as e:
        train_episodes.main(["--merge", str(fb), str(tmp_path / "missing.json")])
    assert e.value.code == 2
    assert "--merge" in capsys.readouterr().err


def _part(method, start, ends, fell, commit="abc", n=4):
    """A --episode-range part of an n-episode set with hand-made per-episode figures (steps
    of 0.02 s, 10 steps = 0.2 s a full episode)."""
    k = len(ends)
    return {**_run(method, [], commit=commit, episodes=n, seconds=0.2, dt_step_s=0.02,
                   policy="p", episode_range=[start, start + k]),
            method: dict(end_time_s=[e * 0.02 for e in ends],
                         contact_time_s=[None] * k, fell=list(fell),
                         self_collision=[not f and e < 10 for e, f in zip(ends, fell, strict=True)],
                         episode_pushes=[1] * k, wall_s=2.0)}


def test_join_tiles_parts_into_the_result_of_the_whole_set(tmp_path):
    """--join: parts 2:4 and 0:2 (in that order) give the per-episode lists of the whole set in
    episode order and the summary that summarize() gives for the whole arrays; gaps, overlaps,
    a short set, other episodes or another policy are refused, naming what differs."""
    import json

    ends, fell = [10, 3, 7, 5], [False, True, True, False]
    whole = train_episodes.summarize(
        dict(end_step=np.array(ends), fell=np.array(fell),
             self_collision=np.array([False, False, False, True]),
             pushes=np.ones(4), contact_step=np.full(4, 10), wall_s=4.0), 10, 0.02)
    out = train_episodes.join([_part("rl", 2, ends[2:], fell[2:], commit="c2"),
                               _part("rl", 0, ends[:2], fell[:2])])
    assert "episode_range" not in out and "baseline" not in out
    assert out["rl"]["end_time_s"] == pytest.approx([e * 0.02 for e in ends])
    assert out["rl"]["fell"] == fell
    for k, v in whole.items():
        assert out["rl"][k] == (pytest.approx(v) if isinstance(v, float) else v), k
    assert [p["episode_range"] for p in out["parts"]] == [[0, 2], [2, 4]]
    assert [p["commit"] for p in out["parts"]] == ["abc", "c2"]
    # a joined result pairs with a whole run of the other method (--merge)
    base = _run("baseline", [0.1, 0.1, 0.1, 0.1], episodes=4, seconds=0.2)
    assert train_episodes.merge(base, out)["paired"]["rl_longer"] == 2
    with pytest.raises(ValueError, match="parts before it end at 2"):
        train_episodes.join([_part("rl", 0, ends[:2], fell[:2]),
                             _part("rl", 3, ends[3:], fell[3:])])
    with pytest.raises(ValueError, match="parts before it end at 2"):
        train_episodes.join([_part("rl", 0, ends[:2], fell[:2]),
                             _part("rl", 1, ends[1:], fell[1:])])
    with pytest.raises(ValueError, match="end at episode 2, not at 4"):
        train_episodes.join([_part("rl", 0, ends[:2], fell[:2])])
    other = {**_part("rl", 2, ends[2:], fell[2:]), "seed": 1}
    with pytest.raises(ValueError, match="differ in seed"):
        train_episodes.join([_part("rl", 0, ends[:2], fell[:2]), other])
    other = {**_part("rl", 2, ends[2:], fell[2:]), "policy": "q"}
    with pytest.raises(ValueError, match="part 1 .* ran policy 'q'"):
        train_episodes.join([_part("rl", 0, ends[:2], fell[:2]), other])
    old = _part("rl", 2, ends[2:], fell[2:])
    del old["rl"]["fell"]
    with pytest.raises(ValueError, match="no per-episode fell for rl"):
        train_episodes.join([_part("rl", 0, ends[:2], fell[:2]), old])
    with pytest.raises(ValueError, match="not the same ones"):
        train_episodes.merge(base, _part("rl", 0, ends[:2], fell[:2]))
    fa, fb, fo = tmp_path / "a.json", tmp_path / "b.json", tmp_path / "o.json"
    fa.write_text(json.dumps(_part("rl", 0, ends[:2], fell[:2])))
    fb.write_text(json.dumps(_part("rl", 2, ends[2:], fell[2:])))
    assert train_episodes.main(["--join", str(fb), str(fa), "--out", str(fo)]) == 0
    assert json.loads(fo.read_text())["rl"]["falls"] == 2
