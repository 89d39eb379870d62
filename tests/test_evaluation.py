"""Evaluation campaigns: seeds run in parallel processes (or Ray tasks), failures
recorded, resumable, summed up with the right arithmetic, compared by seed."""

import json
import sys

import pytest

from ramo_drake.application import evaluation
from ramo_drake.application.campaign_results import compare, compare_markdown, summarize
from ramo_drake.application.evaluation import parse_seeds, run_campaign
from ramo_drake.application.report import run_pick_and_place
from ramo_drake.application.statistics import (mcnemar_exact, paired_bootstrap_interval,
                                               wilson_interval)
from ramo_drake.cli import main
from ramo_drake.config.overrides import with_overrides
from ramo_drake.config.scenario import DEFAULT_SCENARIO, with_seed

# One item in the bin: a whole pick in about 12 simulated seconds.
SHORT = ["clutter.count=1", "clutter.types=[can, parcel]", "sequencer.time_limit=30"]


def test_wilson_interval_against_known_values():
    # 89 of 100 (the measurement): 81.4% to 93.7%.
    assert wilson_interval(89, 100) == pytest.approx((0.81374, 0.93750), abs=1e-4)
    assert wilson_interval(0, 10) == pytest.approx((0.0, 0.27753), abs=1e-4)
    assert wilson_interval(10, 10) == pytest.approx((0.72247, 1.0), abs=1e-4)
    assert wilson_interval(0, 0) == (0.0, 1.0)


def test_exact_mcnemar_against_the_binomial_tail():
    assert mcnemar_exact(1, 9) == pytest.approx(2 * 11 / 1024)
    assert mcnemar_exact(9, 1) == pytest.approx(2 * 11 / 1024)
    assert mcnemar_exact(0, 5) == pytest.approx(2 / 32)
    assert mcnemar_exact(3, 3) == 1.0 and mcnemar_exact(0, 0) == 1.0


def test_paired_bootstrap_interval_covers_the_mean_and_is_seeded():
    d = [0.1, 0.2, 0.0, 0.3, 0.1, 0.2, 0.1, 0.0]
    low, high = paired_bootstrap_interval(d)
    assert low < sum(d) / len(d) < high and high - low < 0.2
    assert paired_bootstrap_interval(d) == (low, high)
    assert paired_bootstrap_interval([0.5] * 5) == (0.5, 0.5)


def test_seeds_are_a_range_or_a_list_and_nothing_else_is_taken():
    assert parse_seeds("3:6") == [3, 4, 5]
    assert parse_seeds("3,7,11,7") == [3, 7, 11]
    for bad in ("5:5", "a:b", "", "1,x"):
        with pytest.raises(ValueError, match="--seeds"):
            parse_seeds(bad)


def test_set_with_an_unknown_field_exits_2_naming_it(tmp_path, capsys):
    code = main(["evaluate", "--seeds", "0:2", "-o", str(tmp_path / "c"),
                 "--set", "controller.nominal_sdoot=0.5"])
    assert code == 2
    err = capsys.readouterr().err
    assert "controller.nominal_sdoot: unknown field" in err and "nominal_sdot" in err
    assert not (tmp_path / "c").exists()


def test_set_changes_the_field_and_is_checked_like_the_file(default_scenario):
    loaded = with_overrides(default_scenario, ["controller.nominal_sdot=0.5",
                                               "clutter.types=[ball]"])
    assert loaded.scenario.controller.nominal_sdot == 0.5
    assert loaded.scenario.clutter.types == ["ball"]
    assert loaded.scenario.clutter.count == default_scenario.scenario.clutter.count
    assert default_scenario.scenario.controller.nominal_sdot != 0.5  # not modified
    with pytest.raises(ValueError, match="clutter.count: expected an integer"):
        with_overrides(default_scenario, ["clutter.count=many"])
    with pytest.raises(ValueError, match="controller.nominal_sdot: expected a positive"):
        with_overrides(default_scenario, ["controller.nominal_sdot=-1"])


def _record(seed, picks, **summary):
    """A seed report as a run writes it (only the fields the summaries read)."""
    items = [{"object": name, "type": name.split("_")[0], "success": ok,
              "outcome": "in the box" if ok else "stalled in depart at s = 0.12",
              "grasp_surface": "top", "start_s": 2.0 + 12 * i, "approach_s": 4.0,
              "depart_s": 5.0, "min_clearance_m": 0.02, "arm_tool_contacts": contacts,
              "held_item_contacts": 0, "contact_phases": []}
             for i, (name, ok, contacts) in enumerate(picks)]
    base = {"outcome": "completed", "items": len(picks), "attempted": len(picks),
            "picked": sum(ok for _, ok, _ in picks), "not_attempted": [],
            "arm_tool_contacts": sum(c for *_, c in picks), "simulated_s": 60.0,
            "wall_s": 40.0, "realtime_rate": 1.5,
            "tick_ms": {"median": 1, "p99": 2, "max": 3, "count": 10},
            "qp_tick_ms": {"median": 1, "p99": 2, "max": 3, "count": 8}}
    return {"seed": seed, "picks": items, "summary": {**base, **summary}}


def _write(directory, records):
    directory.mkdir()
    for r in records:
        (directory / f"seed_{r['seed']}.json").write_text(json.dumps(r))


def test_compare_pairs_items_by_seed(tmp_path, capsys):
    a, b = tmp_path / "a", tmp_path / "b"
    _write(a, [_record(0, [("can_0", True, 0), ("ball_1", False, 1)]),
               _record(1, [("can_0", False, 0), ("parcel_1", False, 0)]),
               _record(7, [("can_0", True, 0)])])  # only in A: not paired
    _write(b, [_record(0, [("can_0", True, 0), ("ball_1", True, 0)]),
               _record(1, [("can_0", True, 0), ("parcel_1", False, 0)])])
    result = compare(a, b)
    assert result["seeds"] == [0, 1] and result["items"] == 4
    assert result["discordant"] == {"only_a": 0, "only_b": 2}
    assert result["mcnemar_p"] == pytest.approx(0.5)
    assert result["in_box_a"]["successes"] == 1 and result["in_box_b"]["successes"] == 3
    assert result["in_box_difference"] == pytest.approx(0.5)
    assert result["arm_tool_contacts"] == {**result["arm_tool_contacts"], "a": 1, "b": 0}
    assert main(["evaluate", "compare", str(a), str(b), "-o", str(tmp_path / "cmp")]) == 0
    assert "McNemar p = 0.5" in capsys.readouterr().out
    assert (tmp_path / "cmp" / "compare.png").stat().st_size > 1000


def test_the_intruder_is_summed_up_and_compared_when_runs_had_one(tmp_path, capsys):
    a, b = tmp_path / "a", tmp_path / "b"
    _write(a, [_record(0, [("can_0", True, 0)], intruder_contacts=0, intruder_clearance_m=0.12),
               _record(1, [("can_0", True, 0)], intruder_contacts=0, intruder_clearance_m=0.05)])
    _write(b, [_record(0, [("can_0", False, 2)], intruder_contacts=2,
                       intruder_clearance_m=-0.004),
               _record(1, [("can_0", True, 0)], intruder_contacts=0, intruder_clearance_m=0.2)])
    s = summarize(b)
    assert s["intruder_contacts"] == 2
    assert s["intruder_clearance_m"]["min"] == pytest.approx(-0.004)
    assert s["intruder_clearance_m"]["runs_closer"] == 1
    result = compare(a, b)
    assert result["per_seed_intruder_clearance_m"]["0"] == [0.12, -0.004]
    assert main(["evaluate", "compare", str(a), str(b), "-o", str(tmp_path / "cmp")]) == 0
    table = capsys.readouterr().out
    assert "| contacts with the intruder | 0 | 2 |" in table
    assert "-0.4 cm least" in table and "1 of 2 runs closer than 3 cm" in table
    # Runs without an intruder have no such rows.
    plain = tmp_path / "plain"
    _write(plain, [_record(0, [("can_0", True, 0)])])
    assert "clearance to the intruder" not in compare_markdown(compare(plain, plain))


def test_summary_counts_by_type_and_failures(tmp_path):
    d = tmp_path / "c"
    _write(d, [_record(0, [("can_0", True, 0), ("ball_1", False, 2)]),
               _record(1, [("can_0", True, 0)]),
               {"seed": 2, "picks": [], "summary": {"outcome": "crashed",
                                                    "reason": "exit code 1: boom"}}])
    s = summarize(d)
    assert s["in_box_of_attempted"]["successes"] == 2
    assert s["in_box_of_attempted"]["trials"] == 3
    assert s["by_type"]["can"]["rate"] == 1.0 and s["by_type"]["ball"]["rate"] == 0.0
    assert s["failures"] == {"stalled in depart": 1}
    assert s["failed_runs"] == {"2": "exit code 1: boom"}
    assert s["arm_tool_contacts"] == 2
    assert s["cycle_s"]["median"] == pytest.approx(12.0)


@pytest.fixture(scope="module")
def campaign(tmp_path_factory):
    """Seeds 0 and 1 of a one-item bin, run as a campaign of two local workers."""
    directory = tmp_path_factory.mktemp("campaign")
    summary = run_campaign(DEFAULT_SCENARIO, [0, 1], directory, workers=2, assignments=SHORT,
                           quiet=True, timeout=600)
    return directory, summary


@pytest.mark.xdist_group("campaign")
def test_a_campaign_runs_every_seed_and_writes_its_summary_and_plots(campaign):
    directory, summary = campaign
    assert summary["seeds"] == [0, 1] and summary["runs"] == {"completed": 2}
    for seed in (0, 1):
        report = json.loads((directory / f"seed_{seed}.json").read_text())
        assert report["seed"] == seed and report["summary"]["items"] == 1
        assert report["picks"][0]["success"], report["picks"]
    assert summary["in_box_of_attempted"]["successes"] == 2
    written = json.loads((directory / "summary.json").read_text())
    assert written["campaign"]["set"] == SHORT
    assert "items in the box / attempted | 2/2" in (directory / "summary.md").read_text()
    for plot in ("outcomes.png", "cycle_and_clearance.png", "ticks.png"):
        assert (directory / plot).stat().st_size > 1000
    assert not list(directory.glob(".*"))  # no scratch files left


@pytest.mark.xdist_group("campaign")
def test_resume_runs_only_what_is_missing_and_nothing_is_overwritten_silently(campaign):
    directory, _ = campaign
    before = {s: (directory / f"seed_{s}.json").read_text() for s in (0, 1)}
    with pytest.raises(ValueError, match="--resume"):
        run_campaign(DEFAULT_SCENARIO, [0, 1], directory, assignments=SHORT, quiet=True)
    summary = run_campaign(DEFAULT_SCENARIO, [0, 1], directory, assignments=SHORT, quiet=True,
                           resume=True)
    assert summary["campaign"]["seeds_run"] == 0
    assert {s: (directory / f"seed_{s}.json").read_text() for s in (0, 1)} == before


@pytest.mark.xdist_group("campaign")
def test_a_seed_that_crashes_or_hangs_is_recorded_and_the_rest_finish(campaign, tmp_path,
                                                                      monkeypatch):
    # Seed 0's worker hands back the report a real run of it wrote (the campaign
    # fixture's), so that the only seed the timeout stops is the one that hangs, however
    # busy the machine is.
    ran, _ = campaign
    written = json.loads((ran / "seed_0.json").read_text())
    del written["seed"]

    def command(scenario, seed, report, assignments):
        if seed == 1:
            return [sys.executable, "-c", "raise SystemExit('boom: a bug in seed 1')"]
        if seed == 2:
            return [sys.executable, "-c", "import time; time.sleep(120)"]
        return [sys.executable, "-c", "import pathlib, sys; pathlib.Path(sys.argv[1])"
                ".write_text(sys.argv[2])", str(report), json.dumps(written)]

    monkeypatch.setattr(evaluation, "worker_command", command)
    summary = run_campaign(DEFAULT_SCENARIO, [0, 1, 2], tmp_path, workers=3, assignments=SHORT,
                           quiet=True, timeout=20)
    assert summary["runs"] == {"completed": 1, "crashed": 1, "timeout": 1}
    assert summary["failed_runs"]["1"] == "exit code 1: boom: a bug in seed 1"
    assert "killed" in summary["failed_runs"]["2"]
    # --resume runs the failed seeds again, not the complete one.
    monkeypatch.setattr(evaluation, "worker_command", lambda *a: [sys.executable, "-c", "1"])
    summary = run_campaign(DEFAULT_SCENARIO, [0, 1, 2], tmp_path, assignments=SHORT,
                           quiet=True, resume=True, timeout=20)
    assert summary["campaign"]["seeds_run"] == 2


@pytest.mark.xdist_group("campaign")
def test_the_same_seed_gives_the_same_report_in_one_process_and_in_two(campaign,
                                                                       default_scenario):
    directory, _ = campaign
    loaded = with_seed(with_overrides(default_scenario, SHORT), 1)
    first, _ = run_pick_and_place(loaded)
    second, _ = run_pick_and_place(loaded)
    other_process = json.loads((directory / "seed_1.json").read_text())

    def essentials(report):
        picks = [(p["object"], p["outcome"], p["success"], p["grasp_surface"],
                  [round(float(v), 9) for v in p["grasp_features"].values()],
                  p["robot_contacts"]) for p in report["picks"]]
        s = report["summary"]
        return picks, s["simulated_s"], s["picked"], s["robot_contacts"]

    assert essentials(first) == essentials(second) == essentials(other_process)


def test_a_campaign_runs_on_a_local_ray_cluster(tmp_path):
    import ray  # the cluster extra, which the README's set-up installs
    ray.init(num_cpus=2, include_dashboard=False, log_to_driver=False)
    try:
        # What is tested is the way there and back through Ray, not the picking: each
        # seed stops after 3 simulated seconds. Ray's tasks slow down far more than a
        # local pool's on a busy machine (two seeds of SHORT: 32 s alone, 253 s beside
        # a two-worker campaign; these two, 388 s beside two campaigns), hence the
        # generous timeout, which only bounds a hang.
        summary = run_campaign(DEFAULT_SCENARIO, [3, 4], tmp_path,
                               assignments=SHORT + ["sequencer.time_limit=3"], quiet=True,
                               ray_address="auto", timeout=1200)
    finally:
        ray.shutdown()
    assert summary["runs"] == {"time limit": 2}
    assert summary["campaign"]["ray"] == "auto"
    assert [json.loads((tmp_path / f"seed_{s}.json").read_text())["seed"] for s in (3, 4)] \
        == [3, 4]
