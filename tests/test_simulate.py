"""The simulate CLI: its JSON schema on a short run, and usage errors that name the argument."""

import json
import subprocess
import sys

import pytest

from kangaroo_mjx import simulate


@pytest.mark.parametrize("bad, needle", [
    (["--push", "100,90"], "--push"),
    (["--push", "100,abc,1"], "--push"),
    (["--push", "-5,90,1"], "FORCE_N"),
    (["--push", "100,90,-1"], "T_S"),
    (["--seconds", "0"], "--seconds"),
    (["--vref", "nan"], "--vref"),
    (["--mode", "fast"], "--mode"),
    (["--policy", "somewhere"], "--policy applies only with --mode rl"),
    (["--mode", "rl", "--policy", "/nonexistent"], "policy.msgpack"),
    (["--mode", "rl", "--theta", "30"], "--theta"),
    (["--theta", "30"], "--theta"),  # theta without parametrised mode
    (["--window", "1,2"], "--window"),  # a window without parametrised mode
    (["--mode", "parametrised_qp", "--window", "2,1"], "--window needs 0 <= T0 < T1"),
    (["--mode", "parametrised_qp", "--window", "2"], "--window expects T0,T1"),
    (["--set", "planner.T_ss_min_s=-1"], "T_ss_min_s must lie in"),
    (["--set", "nope.x=1"], "SECTION one of"),
    (["--mode", "parametrised_qp", "--f", "6"], "planner.f_max_hz"),  # the setup's range
])
def test_bad_arguments_give_usage_error(bad, needle, capsys):
    with pytest.raises(SystemExit) as e:
        simulate.main(bad + ["--json"])
    assert e.value.code == 2
    err = capsys.readouterr().err
    assert "usage:" in err and needle in err, err


def test_json_schema(capsys):
    rc = simulate.main(["--seconds", "0.6", "--vref", "0.3", "--push", "100,90,0.2",
                        "--push", "50,0,0.4", "--json", "--quiet"])
    assert rc == 0
    out = capsys.readouterr().out.strip().splitlines()
    assert len(out) == 1, out
    res = json.loads(out[0], parse_constant=lambda c: pytest.fail(f"non-JSON constant {c}"))
    assert set(simulate.RESULT_KEYS) <= set(res)
    assert isinstance(res["fell"], bool) and isinstance(res["self_collision"], bool)
    assert res["fell"] is False and res["fall_time_s"] is None
    # the speed window starts at 1 s, after the start from rest: none in a 0.6 s run
    assert res["mean_speed_mps"] is None
    assert isinstance(res["max_lateral_dev_m"], float) and res["max_lateral_dev_m"] >= 0
    assert len(res["pushes"]) == 2
    for p, (f, d, t) in zip(res["pushes"], [(100, 90, 0.2), (50, 0, 0.4)], strict=True):
        assert set(simulate.PUSH_KEYS) <= set(p)
        assert (p["force_N"], p["dir_deg"], p["t_s"]) == (f, d, t)
        # the 3 s recovery window is not complete in a 0.6 s run
        assert p["window_complete"] is False and p["recovered"] is False
        assert p["recovery_time_s"] is None
    assert res["sim_time_s"] == pytest.approx(0.6, abs=2e-3)


def test_importing_the_simulator_leaves_stdout_clean():
    """mujoco-mjx prints notes about its optional Warp backend to stdout on import; the CLI's
    --json stdout must stay one JSON object, so the package sends them to stderr. In a fresh
    interpreter, since the notes come only at the first import."""
    code = "import kangaroo_mjx.simulate, kangaroo_mjx.envs.walking_sim"
    r = subprocess.run([sys.executable, "-c", code],
                       capture_output=True, text=True, timeout=120, check=True)
    assert r.stdout == "", r.stdout
