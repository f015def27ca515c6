"""`hil campaign`: the table and aggregate of a few real one-object runs, the same through a local Ray, resume
after an interruption (SIGTERM) and a kill (SIGKILL), crashed, dead and hung runs (pool and Ray), bad input.

The real runs are a one-object scenario (red_sphere, about 5 s each) on the built-in pulse-card bench
with a lenient wall clock (`_tolerant_bench`); the bookkeeping tests use the stand-in runners of
tests/campaign_runners.py, which take no time.
"""

from __future__ import annotations

import contextlib
import io
import json
import os
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

import pytest

from hil.cli import main
from hil.tools.campaign import CampaignSpec, parse_seeds, run_campaign, seeds_text
from hil.tools.campaign_table import COLUMNS, Row, read_csv, wilson_interval

TESTS = Path(__file__).resolve().parent
REPO = TESTS.parent
ONE_OBJECT = '[scenario]\ntasks = ["red_sphere"]\n\n[success]\nmin_placed = 1\n'
PNG_SIGNATURE = b"\x89PNG\r\n\x1a\n"
NOT_COMPARED = ("wall_time_s", "recording", "replay")


def _scenario(directory: Path, text: str = ONE_OBJECT, name: str = "one_object.toml") -> Path:
    path = directory / name
    path.write_text(text)
    return path


def _tolerant_bench(directory: Path) -> Path:
    """The built-in pulse-card bench, each reply try 0.5 s instead of 0.05 s: a try runs on the wall clock even
    in lockstep, and two concurrent runs on a loaded two-core machine (Ray's own processes beside them) can
    stall a run's loop that long: a lost reply is then the bench's behaviour under load, not the campaign's,
    and would make these tests flaky. (The card's watchdog is off in lockstep.)"""
    from hil.run.config_files import builtin_config

    text = builtin_config("pulse_card_5dof.toml").read_text()
    assert "reply_timeout = 0.05 " in text
    path = directory / "tolerant_bench.toml"
    path.write_text(text.replace("reply_timeout = 0.05 ", "reply_timeout = 0.5 "))
    return path


def _comparable(rows: list[Row]) -> list[dict]:
    return [{c: getattr(r, c) for c in COLUMNS if c not in NOT_COMPARED} for r in rows]


@pytest.fixture(scope="module")
def pool_campaign(tmp_path_factory: pytest.TempPathFactory) -> dict:
    """`hil campaign` of 3 real one-object runs in 2 worker processes (what several tests read)."""
    tmp = tmp_path_factory.mktemp("pool")
    out, agg = tmp / "campaign", tmp / "aggregate.json"
    scenario, bench = _scenario(tmp), _tolerant_bench(tmp)
    stdout, stderr = io.StringIO(), io.StringIO()
    with contextlib.redirect_stdout(stdout), contextlib.redirect_stderr(stderr):
        code = main(["campaign", str(scenario), "--bench", str(bench), "--seeds", "0-2", "--workers", "2",
                     "--out", str(out), "--json", str(agg)])
    return {"code": code, "out": out, "stdout": stdout.getvalue(), "stderr": stderr.getvalue(), "json": agg,
            "scenario": scenario, "bench": bench}


@pytest.mark.timeout(120)
def test_a_campaign_of_three_seeds_writes_the_table_and_the_aggregate(pool_campaign: dict) -> None:
    out, text = pool_campaign["out"], pool_campaign["stdout"]
    assert pool_campaign["code"] == 0, (pool_campaign["stdout"], pool_campaign["stderr"])
    rows = read_csv(out / "campaign.csv")
    assert [r.seed for r in rows] == [0, 1, 2]
    assert [r.status for r in rows] == ["ok"] * 3 and all(r.success for r in rows)
    assert all(r.fault == "none" and r.objects_placed == 1 and r.objects_total == 1 for r in rows)
    assert all(r.sim_time_s and r.time_per_object_s == pytest.approx(r.sim_time_s) for r in rows)
    for r in rows:  # each run's recording and summary, what `hil run --out --summary` writes
        assert Path(r.recording).is_file() and r.replay == f"hil replay {r.recording}"
        summary = json.loads((out / "runs" / "none" / f"seed-{r.seed:04d}.json").read_text())
        assert summary["recording"] == r.recording and summary["seed"] == r.seed and summary["success"]
    import pyarrow.parquet as pq

    assert pq.read_table(out / "campaign.parquet").to_pylist() == [
        {c: getattr(r, c) for c in COLUMNS} for r in rows]
    assert "runs: 3 (3 ok, 0 failed, 0 crashed, 0 hung)" in text
    assert "success rate: 100.0 % (3/3), 95 % Wilson interval [43.9 %, 100.0 %]" in text
    assert "time per placed object (simulated s" in text and "p50" in text and "p99" in text
    agg = json.loads(pool_campaign["json"].read_text())
    assert agg["runs"] == 3 and agg["success_rate"] == 1.0
    assert agg["success_ci95"] == pytest.approx([0.4385, 1.0], abs=1e-4)
    assert agg["time_per_object_s"]["p50"] == pytest.approx(rows[0].time_per_object_s, rel=0.2)
    assert json.loads((out / "aggregate.json").read_text()) == agg


def test_the_plot_is_a_png(pool_campaign: dict) -> None:
    pytest.importorskip("matplotlib")
    from matplotlib.image import imread

    png = pool_campaign["out"] / "campaign.png"
    assert png.read_bytes()[:8] == PNG_SIGNATURE
    height, width, _ = imread(png).shape
    assert width > 600 and height > 300


# --- crashed, dead and hung runs ---------------------------------------------------------------------
def _faulty_spec(tmp_path: Path) -> CampaignSpec:
    return CampaignSpec(scenario=_scenario(tmp_path), seeds=(0, 1, 2, 3, 4, 5), timeout_s=2.5)


@pytest.fixture(scope="module")
def faulty_campaign(tmp_path_factory: pytest.TempPathFactory):
    """Seeds 0-5 in 2 processes: 1 raises, 2 hangs past the 2.5 s limit, 3 kills its process, 4 fails."""
    tmp = tmp_path_factory.mktemp("faulty")
    return run_campaign(_faulty_spec(tmp), tmp / "campaign", workers=2, runner="campaign_runners:faulty")


def _by_seed(rows: list[Row]) -> dict[int, Row]:
    return {r.seed: r for r in rows}


def test_a_run_that_raises_is_a_crashed_row_and_the_campaign_goes_on(faulty_campaign) -> None:
    rows = _by_seed(read_csv(faulty_campaign.out_dir / "campaign.csv"))
    assert sorted(rows) == [0, 1, 2, 3, 4, 5]
    assert rows[1].status == "crashed" and not rows[1].success
    assert rows[1].error.startswith("RuntimeError: seed 1 breaks [campaign_runners.py:")
    assert rows[0].status == rows[5].status == "ok"
    assert faulty_campaign.exit_code == 1


def test_a_run_whose_process_dies_is_a_crashed_row(faulty_campaign) -> None:
    row = _by_seed(faulty_campaign.rows)[3]
    assert row.status == "crashed" and row.error.startswith("the worker process died (exit code 7); its output: ")


def test_a_run_that_hangs_past_the_timeout_is_a_hung_row(faulty_campaign) -> None:
    row = _by_seed(faulty_campaign.rows)[2]
    assert row.status == "hung" and row.error == "no result within 2.5 s: the run was killed"
    assert 2.5 <= row.wall_time_s < 30
    assert row.replay.startswith("hil replay --recover ")  # what the run recorded before it was killed


def test_a_failed_run_is_a_row_with_its_fault_and_the_aggregate_lists_every_failing_run(faulty_campaign) -> None:
    row = _by_seed(faulty_campaign.rows)[4]
    assert row.status == "failed" and row.first_fault == "pulse_card: joint 2 stalled (period 300)"
    agg = faulty_campaign.aggregate
    assert agg.counts == {"ok": 2, "failed": 1, "crashed": 2, "hung": 1}
    assert [(f["seed"], f["status"]) for f in agg.failing] == [(1, "crashed"), (2, "hung"), (3, "crashed"),
                                                               (4, "failed")]
    lines = "\n".join(agg.lines())
    assert "seed 4 fault none: failed (pulse_card: joint 2 stalled (period 300)): hil replay " in lines


def test_each_fault_plan_runs_every_seed_and_has_its_own_rows(tmp_path: Path,
                                                               capsys: pytest.CaptureFixture[str]) -> None:
    plans = []
    for name, fault in (("stall", "stall"), ("pulled", "unplug")):
        plans.append(tmp_path / f"{name}.toml")
        plans[-1].write_text(f'[faults]\n[[faults.at]]\nperiod = 20\nfault = "{fault}"\n'
                             + ('joint = "elbow"\n' if fault == "stall" else ""))
    out = tmp_path / "campaign"
    args = ["campaign", str(_scenario(tmp_path)), "--seeds", "0-1", "--faults", str(plans[0]), "--faults",
            str(plans[1]), "--out", str(out), "--runner", "campaign_runners:fake"]
    assert main(args) == 0
    text = capsys.readouterr().out
    rows = read_csv(out / "campaign.csv")
    assert [(r.fault, r.seed) for r in rows] == [("stall", 0), ("stall", 1), ("pulled", 0), ("pulled", 1)]
    assert all((out / "runs" / r.fault / f"seed-{r.seed:04d}.json").is_file() for r in rows)
    assert "  fault stall: 2/2 ok" in text and "  fault pulled: 2/2 ok" in text
    manifest = json.loads((out / "campaign.json").read_text())
    assert [f["name"] for f in manifest["faults"]] == ["stall", "pulled"] and manifest["seeds"] == "0-1"
    twice = ["campaign", str(_scenario(tmp_path)), "--seeds", "0", "--faults", str(plans[0]), "--faults",
             str(plans[0]), "--out", str(tmp_path / "c2")]
    assert main(twice) == 2 and "two fault plans named 'stall'" in capsys.readouterr().err


# --- resume --------------------------------------------------------------------------------------------
def _log(out: Path) -> list[str]:
    path = out / "starts.log"
    return path.read_text().split("\n") if path.exists() else []


def _wait_until_seed_1_is_running(out: Path, limit_s: float = 60.0) -> None:
    deadline = time.monotonic() + limit_s
    while time.monotonic() < deadline:
        if (out / "runs" / "none" / "seed-0000.row.json").exists() and "start 1" in _log(out):
            return
        time.sleep(0.05)
    raise AssertionError(f"seed 1 never started: {_log(out)}")


def _check_resumed(out: Path) -> None:
    log = _log(out)
    assert log.count("start 0") == 1 and log.count("done 0") == 1, log  # recorded: not run again
    assert log.count("start 1") == 2 and log.count("done 1") == 1, log  # interrupted, run again
    assert log.count("start 2") == 1 and log.count("done 2") == 1, log
    rows = read_csv(out / "campaign.csv")
    assert [(r.seed, r.status) for r in rows] == [(0, "ok"), (1, "ok"), (2, "ok")]


def test_a_campaign_stopped_by_sigterm_resumes_and_runs_each_seed_once(tmp_path: Path, monkeypatch: pytest.MonkeyPatch,
                                                                       capsys: pytest.CaptureFixture[str]) -> None:
    scenario, out, block = _scenario(tmp_path), tmp_path / "campaign", tmp_path / "block"
    args = ["campaign", str(scenario), "--seeds", "0-2", "--workers", "1", "--out", str(out),
            "--runner", "campaign_runners:counting"]
    monkeypatch.setenv("CAMPAIGN_BLOCK", str(block))
    block.touch()  # seed 1 waits for it to go

    def stop_when_seed_1_runs() -> None:
        _wait_until_seed_1_is_running(out)
        os.kill(os.getpid(), signal.SIGTERM)  # the CLI turns it into KeyboardInterrupt

    stopper = threading.Thread(target=stop_when_seed_1_runs, daemon=True)
    stopper.start()
    assert main(args) == 130
    stopper.join(10)
    err = capsys.readouterr().err
    assert "interrupted; 1 runs recorded" in err and "run the same command again to resume" in err
    assert [r.seed for r in read_csv(out / "campaign.csv")] == [0]  # the table of what was recorded
    block.unlink()
    assert main(args) == 0
    assert "ran 2 runs (1 recorded before)" in capsys.readouterr().out
    _check_resumed(out)


@pytest.mark.timeout(120)
def test_a_killed_campaign_resumes_and_runs_each_seed_once(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    scenario, out, block = _scenario(tmp_path), tmp_path / "campaign", tmp_path / "block"
    args = ["campaign", str(scenario), "--seeds", "0-2", "--workers", "1", "--out", str(out),
            "--runner", "campaign_runners:counting"]
    monkeypatch.setenv("CAMPAIGN_BLOCK", str(block))
    block.touch()
    env = {**os.environ, "PYTHONPATH": os.pathsep.join([str(REPO), str(TESTS), os.environ.get("PYTHONPATH", "")])}
    proc = subprocess.Popen([sys.executable, "-m", "hil", *args], env=env, cwd=tmp_path,
                            stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    try:
        _wait_until_seed_1_is_running(out)
        proc.kill()  # SIGKILL: no clean-up of any kind
        proc.wait(10)
    finally:
        if proc.poll() is None:
            proc.kill()
    log = (out / "logs" / "worker-1.log").read_text().split("\n")
    worker_pids = [int(line.split()[2].rstrip(":")) for line in log if line.startswith("campaign worker ")]
    deadline = time.monotonic() + 10
    while any(_alive(pid) for pid in worker_pids) and time.monotonic() < deadline:
        time.sleep(0.1)
    assert worker_pids and not any(_alive(pid) for pid in worker_pids), "an orphaned worker outlived its campaign"
    block.unlink()
    result = run_campaign(CampaignSpec(scenario=scenario, seeds=(0, 1, 2)), out, workers=1,
                          runner="campaign_runners:counting")
    assert result.ran == 2 and result.resumed == 1 and result.exit_code == 0
    _check_resumed(out)


def _alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    try:  # a zombie (not reaped yet) is gone too
        return Path(f"/proc/{pid}/stat").read_text().split()[2] != "Z"
    except OSError:
        return False


def test_runs_side_by_side_are_told_so_and_a_lone_run_is_not(tmp_path: Path) -> None:
    """Several benches at once on one machine leave the CPUs to the scheduler (hil/run/control_cpu.py)."""
    scenario = _scenario(tmp_path)
    for workers, seeds, alone in ((2, (0, 1, 2), False), (1, (0, 1), True), (2, (0,), True)):
        out = tmp_path / f"campaign-{workers}-{len(seeds)}"
        run_campaign(CampaignSpec(scenario=scenario, seeds=seeds), out, workers=workers,
                     runner="campaign_runners:alone_marking")
        marks = {p.read_text() for p in (out / "runs" / "none").glob("*.mcap")}
        assert marks == {f"alone={alone}"}, (workers, seeds)


def test_a_half_written_result_is_run_again(tmp_path: Path) -> None:
    spec = CampaignSpec(scenario=_scenario(tmp_path), seeds=(0, 1))
    out = tmp_path / "campaign"
    assert run_campaign(spec, out, workers=1, runner="campaign_runners:fake").ran == 2
    runs = out / "runs" / "none"
    (runs / "seed-0001.row.json").write_text('{"seed": 1, "fault": "no')  # torn: not a result
    (runs / ".seed-0001.row.json.99.tmp").write_text("{")  # a kill mid-write leaves only this
    result = run_campaign(spec, out, workers=1, runner="campaign_runners:fake")
    assert (result.ran, result.resumed) == (1, 1)
    assert [r.status for r in result.rows] == ["ok", "ok"] and not list(runs.glob(".*.tmp"))


# --- bad input -----------------------------------------------------------------------------------------
@pytest.mark.parametrize("seeds", ["", "a-b", "5-3", "-1", "1,,2", "0-4;7"])
def test_a_bad_seed_list_is_one_line_and_exit_2(tmp_path: Path, seeds: str, capsys: pytest.CaptureFixture[str]) -> None:
    with pytest.raises(SystemExit) as exc:
        main(["campaign", str(_scenario(tmp_path)), "--seeds", seeds, "--out", str(tmp_path / "c")])
    err = capsys.readouterr().err
    assert exc.value.code == 2 and err.count("\n") == 1 and "--seeds" in err
    assert not (tmp_path / "c").exists()


def test_a_missing_scenario_is_one_line_and_exit_2(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    code = main(["campaign", str(tmp_path / "nope.toml"), "--seeds", "0-2", "--out", str(tmp_path / "c")])
    err = capsys.readouterr().err
    assert code == 2 and err == f"hil campaign: {tmp_path / 'nope.toml'}: no such file\n"


def test_resuming_into_a_directory_of_another_campaign_is_refused(tmp_path: Path,
                                                                   capsys: pytest.CaptureFixture[str]) -> None:
    out = tmp_path / "campaign"
    plan = tmp_path / "stall.toml"
    plan.write_text('[faults]\n[[faults.at]]\nperiod = 20\nfault = "stall"\njoint = "elbow"\n')
    base = ["--seeds", "0", "--out", str(out), "--runner", "campaign_runners:fake"]
    assert main(["campaign", str(_scenario(tmp_path)), *base]) == 0
    capsys.readouterr()
    other = _scenario(tmp_path, ONE_OBJECT.replace("min_placed = 1", "min_placed = -1"), "other.toml")
    for argv, says in (([str(other), *base], "scenario"), ([str(_scenario(tmp_path)), "--faults", str(plan), *base],
                                                          "fault plans"),
                       ([str(_scenario(tmp_path)), *base[:-1], "campaign_runners:counting"], "runner")):
        assert main(["campaign", *argv]) == 2
        err = capsys.readouterr().err
        assert err.count("\n") == 1 and f"holds a different campaign ({says}" in err and "another --out" in err
    assert [r.seed for r in read_csv(out / "campaign.csv")] == [0]  # untouched
    (tmp_path / "stray").mkdir()
    (tmp_path / "stray" / "notes.txt").write_text("mine")
    assert main(["campaign", str(_scenario(tmp_path)), *base[:2], "--out", str(tmp_path / "stray")]) == 2
    assert "not empty and not a campaign directory" in capsys.readouterr().err
    (tmp_path / "stray" / "campaign.json").write_text("{}")
    assert main(["campaign", str(_scenario(tmp_path)), *base[:2], "--out", str(tmp_path / "stray")]) == 2
    assert "campaign.json is not a campaign manifest" in capsys.readouterr().err


def test_a_fault_plan_the_bench_cannot_produce_is_refused_before_any_run(tmp_path: Path,
                                                                         capsys: pytest.CaptureFixture[str]) -> None:
    plan = tmp_path / "melt.toml"
    plan.write_text('[faults]\n[[faults.at]]\nperiod = 20\nfault = "melt"\njoint = "elbow"\n')
    code = main(["campaign", str(_scenario(tmp_path)), "--seeds", "0-9", "--faults", str(plan), "--out",
                 str(tmp_path / "c"), "--runner", "campaign_runners:fake"])
    err = capsys.readouterr().err
    assert code == 2 and err.count("\n") == 1 and "cannot produce 'melt'" in err
    assert not (tmp_path / "c").exists()


def test_ray_taking_the_scenario_as_its_address_is_one_line(tmp_path: Path,
                                                             capsys: pytest.CaptureFixture[str]) -> None:
    """`--ray` takes an optional ADDRESS, so a SCENARIO after it is taken for one: argparse's one line."""
    with pytest.raises(SystemExit) as exc:
        main(["campaign", "--seeds", "0", "--out", str(tmp_path / "c"), "--ray", str(_scenario(tmp_path))])
    assert exc.value.code == 2
    assert capsys.readouterr().err == ("hil campaign: error: the following arguments are required: SCENARIO "
                                       "(see 'hil campaign --help')\n")


def test_a_ray_address_nobody_listens_on_is_one_line(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    pytest.importorskip("ray")
    import socket

    with socket.socket() as free:  # a port nothing listens on
        free.bind(("127.0.0.1", 0))
        port = free.getsockname()[1]
    code = main(["campaign", str(_scenario(tmp_path)), "--seeds", "0", "--ray", f"127.0.0.1:{port}", "--out",
                 str(tmp_path / "c"), "--runner", "campaign_runners:fake"])
    err = capsys.readouterr().err
    assert code == 2 and err == f"hil campaign: --ray 127.0.0.1:{port}: cannot connect (Connection refused)\n"
    assert not (tmp_path / "c").exists()


def test_a_missing_ray_is_one_line_saying_what_to_install(tmp_path: Path, monkeypatch: pytest.MonkeyPatch,
                                                          capsys: pytest.CaptureFixture[str]) -> None:
    monkeypatch.setitem(sys.modules, "ray", None)  # import ray raises ImportError
    code = main(["campaign", str(_scenario(tmp_path)), "--seeds", "0", "--ray", "--out", str(tmp_path / "c"),
                 "--runner", "campaign_runners:fake"])
    assert code == 2
    assert capsys.readouterr().err == "hil campaign: Ray is not installed: pip install 'visual-servo-hil[ray]'\n"
    assert not (tmp_path / "c").exists()


def test_without_matplotlib_the_plot_is_skipped_in_one_line(tmp_path: Path, monkeypatch: pytest.MonkeyPatch,
                                                            capsys: pytest.CaptureFixture[str]) -> None:
    for name in [m for m in sys.modules if m == "matplotlib" or m.startswith("matplotlib.")]:
        monkeypatch.delitem(sys.modules, name)
    monkeypatch.setitem(sys.modules, "matplotlib", None)
    code = main(["campaign", str(_scenario(tmp_path)), "--seeds", "0", "--out", str(tmp_path / "c"),
                 "--runner", "campaign_runners:fake"])
    assert code == 0 and not (tmp_path / "c" / "campaign.png").exists()
    assert "hil campaign: plot skipped: matplotlib is not installed: pip install 'visual-servo-hil[plots]'" \
        in capsys.readouterr().err


# --- the pieces ----------------------------------------------------------------------------------------
def test_seed_lists() -> None:
    assert parse_seeds("7") == (7,)
    assert parse_seeds("0-4,10,12-13") == (0, 1, 2, 3, 4, 10, 12, 13)
    assert parse_seeds(" 3-5 , 4 ") == (3, 4, 5) and len(parse_seeds("0-999")) == 1000
    assert seeds_text(parse_seeds("0-4,10,12-13")) == "0-4,10,12-13"


def test_the_wilson_interval() -> None:
    assert wilson_interval(0, 10) == pytest.approx((0.0, 0.2775), abs=1e-4)
    assert wilson_interval(5, 10) == pytest.approx((0.2366, 0.7634), abs=1e-4)
    assert wilson_interval(10, 10) == pytest.approx((0.7225, 1.0), abs=1e-4)
    assert wilson_interval(0, 0) == (0.0, 1.0)


# --- Ray (last: one local Ray for both, shut down at the end of the module) ----------------------------
@pytest.fixture(scope="module")
def local_ray():
    """A local Ray of 2 CPUs, started as `hil campaign --ray` starts one (`campaign_ray.connect`)."""
    ray = pytest.importorskip("ray")
    from hil.tools.campaign_ray import LOCAL, connect

    started = connect(ray, LOCAL, 2)
    yield ray
    if started:
        ray.shutdown()


@pytest.mark.timeout(120)
def test_the_same_campaign_on_a_local_ray_gives_the_same_table(local_ray, pool_campaign: dict, tmp_path: Path,
                                                                  capsys: pytest.CaptureFixture[str]) -> None:
    out = tmp_path / "ray"
    code = main(["campaign", str(pool_campaign["scenario"]), "--bench", str(pool_campaign["bench"]), "--seeds",
                 "0-2", "--workers", "2", "--ray", "--out", str(out)])
    captured = capsys.readouterr()
    assert code == 0, (captured.out, captured.err)
    rows, pool_rows = read_csv(out / "campaign.csv"), read_csv(pool_campaign["out"] / "campaign.csv")
    assert _comparable(rows) == _comparable(pool_rows)
    for r in rows:  # the driver wrote what each task recorded and returned
        assert Path(r.recording).read_bytes()[:8] == b"\x89MCAP0\r\n"
        summary = json.loads((out / "runs" / "none" / f"seed-{r.seed:04d}.json").read_text())
        assert summary["recording"] == r.recording


@pytest.mark.timeout(120)
def test_crashed_dead_and_hung_runs_on_ray_are_the_same_rows(local_ray, faulty_campaign, tmp_path: Path) -> None:
    result = run_campaign(_faulty_spec(tmp_path), tmp_path / "campaign", workers=2, ray_address="local",
                          runner="campaign_runners:faulty")
    rows, pool_rows = _by_seed(result.rows), _by_seed(faulty_campaign.rows)
    assert [r.status for r in rows.values()] == [r.status for r in pool_rows.values()]
    assert rows[1].error.startswith("RuntimeError: seed 1 breaks")
    assert rows[2].error == "no result within 2.5 s: the task was cancelled"
    assert rows[0].recording and Path(rows[0].recording).read_bytes() == b"stand-in recording of seed 0"
