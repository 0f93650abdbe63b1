"""`maple_rs.report`, `sweep_plan` and `sweep_cells`: the data behind `maple report` and
`maple sweep plan|report`, from the same library as the command line."""

import os
import subprocess

import pytest

import maple_rs
from test_errors import maple_binary


def test_a_report_groups_the_runs_and_matches_the_command_line(maple_run, sac_run, tmp_path):
    paths = [str(maple_run), str(sac_run)]
    got = maple_rs.report(paths)
    labels = sorted(g["label"] for g in got["groups"])
    assert labels == ["maple", "sac-offline"], labels
    maple = next(g for g in got["groups"] if g["label"] == "maple")
    assert maple["task"] == "hopper"
    (run,) = maple["runs"]
    assert run["dir"] == str(maple_run) and run["seed"] == 1 and run["epochs"] == 2
    assert [e for e, _ in run["scores"]] == [0.0, 1.0]
    assert run["last"] == run["scores"][-1][1]
    # One run: the curve is its scores, std 0, one run per epoch.
    assert maple["curve"] == [(e, s, 0.0, 1) for e, s in run["scores"]]
    assert got["skipped"] == []
    assert "| hopper | hopper-random | maple | 1 | 2 |" in got["markdown"]
    binary = maple_binary()
    if binary is None:
        pytest.skip("no maple binary built to compare with")
    out = tmp_path / "report"
    subprocess.run([binary, "report", *paths, "--out", str(out)], check=True, capture_output=True)
    with open(out / "report.md") as f:
        assert f.read() == "# Report\n\n" + got["markdown"]


def test_a_folder_without_runs_is_a_maple_error(tmp_path):
    with pytest.raises(maple_rs.MapleError, match="no run directory"):
        maple_rs.report([str(tmp_path)])
    with pytest.raises(maple_rs.MapleError, match="no such directory"):
        maple_rs.report([str(tmp_path / "gone")])


SWEEP = """
dir = "{dir}"
[base]
algo = "mopo"
env = "hopper"
dataset = "{data}"
reduced = true
[axes]
"set.horizon" = [5, 10]
seed = [0, 1]
"""


def test_a_sweep_is_planned_and_tabulated(tmp_path, hopper_data):
    sweep = tmp_path / "s.toml"
    sweep.write_text(SWEEP.format(dir=tmp_path / "runs", data=hopper_data))
    plan = maple_rs.sweep_plan(str(sweep))
    assert plan["dir"] == str(tmp_path / "runs")
    assert len(plan["runs"]) == 4 and plan["duplicates"] == 0 and plan["missing_data"] == []
    assert plan["ensembles"] == (4, 2), "one fit per model seed (the run seed)"
    # Axes in the sorted order of their keys, the last varying fastest.
    assert [r["label"] for r in plan["runs"]] == [
        "seed=0 horizon=5", "seed=0 horizon=10", "seed=1 horizon=5", "seed=1 horizon=10"]
    assert {r["state"] for r in plan["runs"]} == {"new"}
    assert plan["runs"][1]["values"]["set.horizon"] == 10
    assert plan["runs"][0]["values"]["reduced"] is True
    # Synthetic results in each run directory: score = 10 H + seed.
    for r in plan["runs"]:
        os.makedirs(r["dir"])
        score = 10 * r["values"]["set.horizon"] + r["values"]["seed"]
        with open(os.path.join(r["dir"], "metrics.csv"), "w") as f:
            f.write(f"epoch,eval/normalized_score\n0,1\n1,{score}\n")
    cells = maple_rs.sweep_cells(str(sweep))
    assert cells["axes"] == [{"key": "set.horizon", "values": ["5", "10"]}]
    assert [(c["setting"], c["scores"]) for c in cells["cells"]] == [
        ({"set.horizon": "5"}, [50.0, 51.0]), ({"set.horizon": "10"}, [100.0, 101.0])]
    assert cells["cells"][1]["mean"] == 100.5
    assert abs(cells["cells"][1]["standard_error"] - 0.5) < 1e-12
    assert "**100.5 ± 0.5**" in cells["markdown"]
    assert cells["left_out"] == []
    (tmp_path / "bad.toml").write_text("[axes]\nseed = 3\n")
    with pytest.raises(maple_rs.MapleError, match="must be a list"):
        maple_rs.sweep_plan(str(tmp_path / "bad.toml"))
