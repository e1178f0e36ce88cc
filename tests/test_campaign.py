"""Campaigns (validation.campaigns): expansion and labels, override order, refusal of bad campaign
files and of invalid expanded scenes before any run, resume (a finished run is never recomputed,
also after SIGKILL), executors that give the same table, failing measures, the command line.

The measures are the fixtures of tests/campaign_fixtures.py: deterministic functions of the scene
that simulate nothing and log every execution in ``<output>/executions.log``.
"""
import argparse
import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from campaign_fixtures import PLUGINS, comparable, executions, write_bead_scene, write_campaign
from validation.campaigns.run import report_campaign
from validation.campaigns.spec import parse_override
from validation.campaigns import (DERIVED_KEYS, EXECUTORS, GPU_WORKERS, CampaignError, default_executor, in_process, ExecutorUnavailable, add_cli,
                                  load_campaign, load_table, load_units, main, run_campaign, set_path)
from validation.running.scene import SceneError

TESTS = Path(__file__).resolve().parent
ROOT = TESTS.parent

SWEEP = """
[sweep]
x_over_d = [0.25, 0.5, 0.75]
"external_force.F_g" = [1e-4, -1e-4]
"""
LABELS = [f"x_over_d={x}-F_g={f}" for x in (0.25, 0.5, 0.75) for f in (0.0001, -0.0001)]


@pytest.fixture(autouse=True)
def _env(monkeypatch):
    """Child processes (spawn workers, dask workers, subprocesses) import campaign_fixtures too; its
    hooks are registered as plugins (SOFTMIGRATION_PLUGINS: also for main() and the subprocesses)."""
    monkeypatch.setenv("PYTHONPATH", os.pathsep.join(filter(None, [str(TESTS), os.environ.get("PYTHONPATH")])))
    monkeypatch.setenv("SOFTMIGRATION_PLUGINS", ",".join(PLUGINS))
    monkeypatch.delenv("CAMPAIGN_FIXTURE_SLEEP", raising=False)


def run(path, **kw):
    kw.setdefault("device", "cpu")
    kw.setdefault("executor", "local")
    kw.setdefault("progress", False)
    return run_campaign(path, **kw)


# --------------------------------------------------------------------------------------------------
# expansion
def test_product_expansion_labels_ids_and_run_dirs(tmp_path):
    camp = load_campaign(write_campaign(tmp_path, SWEEP))
    specs = camp.expand("cpu")
    assert [s.label for s in specs] == LABELS
    assert [s.sweep for s in specs][:2] == [{"x_over_d": 0.25, "external_force.F_g": 1e-4},
                                           {"x_over_d": 0.25, "external_force.F_g": -1e-4}]
    assert [s.scene["particle"]["center"] for s in specs[::2]] == [[15.0, 0, 0], [30.0, 0, 0], [45.0, 0, 0]]
    assert [s.scene["external_force"]["F_g"] for s in specs[:2]] == [1e-4, -1e-4]
    assert all(s.variant == "" and s.device == "cpu" for s in specs)
    assert len({s.run_id for s in specs}) == 6
    for s in specs:
        assert s.run_dir == tmp_path / "out" / "runs" / f"{s.label}-{s.run_id[:8]}"
    # stable: the same file expands to the same ids; the device kind (not the index) enters the id
    assert [s.run_id for s in load_campaign(tmp_path / "campaign.toml").expand("cpu")] == [s.run_id for s in specs]
    cuda0, cuda1 = camp.expand("cuda:0"), camp.expand("cuda:1")
    assert [s.run_id for s in cuda0] == [s.run_id for s in cuda1]
    assert not {s.run_id for s in cuda0} & {s.run_id for s in specs}
    assert not (tmp_path / "out").exists()  # expanding writes nothing


def test_zip_expansion_and_duplicate_runs(tmp_path):
    camp = load_campaign(write_campaign(tmp_path, """
[sweep]
mode = "zip"
x_over_d = [0.25, 0.5, -0.5]
"particle.center.2" = [1.0, 2.0, 3.0]
"""))
    specs = camp.expand("cpu")
    assert [s.label for s in specs] == ["x_over_d=0.25-center.2=1.0", "x_over_d=0.5-center.2=2.0",
                                        "x_over_d=-0.5-center.2=3.0"]
    assert [s.scene["particle"]["center"] for s in specs] == [[15.0, 0, 1.0], [30.0, 0, 2.0], [-30.0, 0, 3.0]]
    dup = load_campaign(write_campaign(tmp_path, '[sweep]\nmode = "zip"\nx_over_d = [0.5, 0.5]\n'))
    with pytest.raises(CampaignError, match="same scene"):
        dup.expand("cpu")
    single = load_campaign(write_campaign(tmp_path, "")).expand("cpu")   # no sweep, no variant
    assert [s.label for s in single] == ["camp"] and single[0].sweep == {}


def test_variants_profiles_and_override_order(tmp_path):
    write_bead_scene(tmp_path / "scenes" / "other.toml", name="other", d=40.0, steps=300)
    camp = load_campaign(write_campaign(tmp_path, """
[profile.cpu]
"domain.d" = 30.0
"run.steps" = 50
[profile.cuda]
"run.steps" = 5000
[[variant]]
name = "plain"
[[variant]]
name = "other"
base = "scenes/other.toml"
"run.steps" = 70
"particle.bending" = 4.0
"particle.center.1" = 5.0
[variant.profile.cpu]
"run.steps" = 80
"particle.bending" = 3.0
[variant.particle]
spring_k = 0.2
[sweep]
x_over_d = [0.5]
"particle.n_beads" = [12, 20]
"""))
    cpu = {s.label: s.scene for s in camp.expand("cpu")}
    assert list(cpu) == ["plain-x_over_d=0.5-n_beads=12", "plain-x_over_d=0.5-n_beads=20",
                         "other-x_over_d=0.5-n_beads=12", "other-x_over_d=0.5-n_beads=20"]
    plain, other = cpu["plain-x_over_d=0.5-n_beads=12"], cpu["other-x_over_d=0.5-n_beads=20"]
    # base -> campaign profile -> variant overrides -> variant profile -> sweep; x_over_d last
    assert plain["domain"]["d"] == 30.0 and plain["run"]["steps"] == 50
    assert plain["particle"]["center"] == [15.0, 0.0, 0.0]          # sees the profile's d, not 60
    assert other["meta"]["name"] == "other"                           # the variant's own base
    assert other["domain"]["d"] == 30.0                               # the campaign profile beats the base
    assert other["run"]["steps"] == 80                                # variant profile beats variant
    assert other["particle"]["bending"] == 3.0
    assert other["particle"]["spring_k"] == 0.2                       # nested tables are dotted keys
    assert other["particle"]["n_beads"] == 20                         # the sweep point beats all
    assert other["particle"]["center"] == [15.0, 5.0, 0.0]            # list index, then x_over_d
    cuda = {s.label: s.scene for s in camp.expand("cuda:0")}
    assert cuda["plain-x_over_d=0.5-n_beads=12"]["run"]["steps"] == 5000
    assert cuda["plain-x_over_d=0.5-n_beads=12"]["particle"]["center"][0] == 30.0  # d = 60
    assert cuda["other-x_over_d=0.5-n_beads=12"]["run"]["steps"] == 70
    assert cuda["other-x_over_d=0.5-n_beads=12"]["particle"]["center"][0] == 20.0  # d = 40
    assert cuda["other-x_over_d=0.5-n_beads=12"]["particle"]["bending"] == 4.0


def test_force_sign_derived_key(tmp_path):
    camp = load_campaign(write_campaign(tmp_path, """
[profile.cpu]
"external_force.F_g" = 3e-3
[sweep]
force_sign = [-1, 1]
"""))
    specs = camp.expand("cpu")
    assert [s.label for s in specs] == ["force_sign=-1", "force_sign=1"]
    assert [s.scene["external_force"]["F_g"] for s in specs] == [-3e-3, 3e-3]
    bad = load_campaign(write_campaign(tmp_path, "[sweep]\nforce_sign = [2]\n"))
    with pytest.raises(SceneError, match="force_sign = 2: derived key: must be -1 or 1"):
        bad.expand("cpu")


def test_set_path_and_registries():
    tree = {"particle": {"center": [1.0, 2.0, 3.0]}}
    set_path(tree, "particle.center.2", 9.0)
    set_path(tree, "external_force.F_g", -1.0)
    assert tree == {"particle": {"center": [1.0, 2.0, 9.0]}, "external_force": {"F_g": -1.0}}
    for path, msg in [("particle.center.3", "out of range"), ("particle.center.x", "not an index"),
                      ("external_force.F_g.a", "neither a table nor a list"), ("flow.u.0", "set the whole list")]:
        with pytest.raises(ValueError, match=msg):
            set_path(tree, path, 0.0)
    assert {"x_over_d", "force_sign"} <= set(DERIVED_KEYS) and set(EXECUTORS) == {"local", "processes", "dask"}


def test_default_executor_shares_a_gpu_between_two_processes():
    """Without --executor/--workers a campaign's pool is processes (unless in_process then runs its
    tasks here): all cores on the cpu (the executor's default), GPU_WORKERS = 2 sharing the card on
    cuda; what the user names is kept;
    a scheduler means dask, and a remote scheduler keeps its own workers."""
    assert GPU_WORKERS == 2
    assert default_executor("cpu") == ("processes", None)
    assert default_executor("cuda") == ("processes", 2)
    assert default_executor("cuda", workers=3) == ("processes", 3)
    assert default_executor("cuda", executor="local") == ("local", None)
    assert default_executor("cuda", executor="dask") == ("dask", 2)  # a LocalCluster on the card
    assert default_executor("cuda", scheduler="tcp://h:1") == ("dask", None)
    assert default_executor("cpu", executor="local", workers=4) == ("local", 4)


def test_what_runs_in_this_process():
    """With no executor named: one task runs in this process on any device; on cuda without a
    workers count, single runs and at most one batch do too (a second process only time-slices a
    busy card); two batches, a workers count or a named executor keep the worker processes."""
    run_a, run_b, batch_1, batch_2 = "a", "b", ["c", "d"], ["e", "f"]
    assert in_process("cpu", [batch_1], False, False) and in_process("cuda", [run_a], False, True)
    assert not in_process("cpu", [run_a, run_b], False, False)
    assert not in_process("cpu", [run_a, batch_1], False, False)
    assert in_process("cuda", [run_a, run_b, batch_1], False, False)
    assert not in_process("cuda", [batch_1, batch_2], False, False)
    assert not in_process("cuda", [run_a, run_b], False, True)
    assert not in_process("cuda", [run_a], True, False) and not in_process("cuda", [run_a, run_b], True, False)


def test_one_task_runs_in_this_process_unless_an_executor_is_named(tmp_path):
    """What is to run is one task (one run here): with no executor named it runs in this process,
    recorded as "local"; naming "processes" keeps a worker; two runs go to worker processes."""
    def pids(out):
        return {json.loads(p.read_text())["pid"] for p in Path(out).glob("runs/*/measured.json")}

    one = write_campaign(tmp_path, "[sweep]\nx_over_d = [0.5]\n", name="one", filename="one.toml")
    res = run(one, executor=None, output=tmp_path / "one_default")
    assert res.n_done == 1 and pids(res.output_dir) == {os.getpid()}
    assert json.loads((res.output_dir / "history.json").read_text())[-1]["executor"] == "local"
    named = run(one, executor="processes", workers=1, output=tmp_path / "one_named")
    assert named.n_done == 1 and os.getpid() not in pids(named.output_dir)
    two = write_campaign(tmp_path, "[sweep]\nx_over_d = [0.25, 0.5]\n", name="two", filename="two.toml")
    res2 = run(two, executor=None, workers=1, output=tmp_path / "two_default")
    assert res2.n_done == 2 and os.getpid() not in pids(res2.output_dir)
    assert json.loads((res2.output_dir / "history.json").read_text())[-1]["executor"] == "processes"


# --------------------------------------------------------------------------------------------------
# refusals before anything runs
def _head(measure="campaign_fixtures:measure_ok", base="scenes/ring.toml", extra=""):
    return f'[campaign]\nname = "c"\nmeasure = "{measure}"\nbase = "{base}"\noutput = "out"\n{extra}\n'


BAD_FILES = [
    ("unknown campaign key", _head(extra="bogus = 1") + SWEEP, "campaign.bogus", "1"),
    ("bad mode", _head() + '[sweep]\nmode = "grid"\nx_over_d = [0.5]\n', "sweep.mode", "'grid'"),
    ("zip lengths", _head() + '[sweep]\nmode = "zip"\nx_over_d = [0.25, 0.5]\n"external_force.F_g" = [1e-4]\n',
     "sweep.x_over_d", "x_over_d: 2, external_force.F_g: 1"),
    ("unknown derived key", _head() + "[sweep]\ny_over_length = [0.1, 0.2]\n", "sweep.y_over_length",
     "unknown derived key"),
    ("unknown derived key in a profile", _head() + '[profile.cpu]\nsteps = 5\n', "profile.cpu.steps",
     "unknown derived key"),
    ("missing measure", '[campaign]\nname = "c"\nbase = "scenes/ring.toml"\n' + SWEEP, "campaign.measure",
     "Field required"),
    ("measure not registered (no such module)", _head(measure="no_such_module_xyz:measure") + SWEEP,
     "campaign.measure", "no_such_module_xyz"),
    ("measure not registered (no such function)", _head(measure="campaign_fixtures:nope") + SWEEP,
     "campaign.measure", "nope"),
    ("measure os:system", _head(measure="os:system") + SWEEP, "campaign.measure",
     "'os:system': not a registered measure"),
    ("base missing", _head(base="scenes/nope.toml") + SWEEP, "campaign.base", "nope.toml"),
    ("variant base missing", _head() + '[[variant]]\nname = "v"\nbase = "gone.toml"\n', "variant.0.base",
     "gone.toml"),
    ("sweep value not a list", _head() + "[sweep]\nx_over_d = 0.5\n", "sweep.x_over_d", "non-empty list"),
    ("empty sweep list", _head() + "[sweep]\nx_over_d = []\n", "sweep.x_over_d", "non-empty list"),
    ("unknown table", _head() + "[sweeps]\nx_over_d = [0.5]\n", "sweeps", "Extra inputs"),
    ("unknown profile", _head() + '[profile.gpu]\n"run.steps" = 5\n', "profile.gpu", "Extra inputs"),
    ("bad name", '[campaign]\nname = "a b"\nmeasure = "campaign_fixtures:measure_ok"\nbase = "scenes/ring.toml"\n',
     "campaign.name", "'a b'"),
    ("duplicate variant", _head() + '[[variant]]\nname = "v"\n[[variant]]\nname = "v"\n', "variant.1.name",
     "duplicate"),
]


@pytest.mark.parametrize("text, key, value", [b[1:] for b in BAD_FILES], ids=[b[0] for b in BAD_FILES])
def test_bad_campaign_file_refused_before_any_run(tmp_path, monkeypatch, text, key, value):
    monkeypatch.chdir(tmp_path)
    write_bead_scene(tmp_path / "scenes" / "ring.toml")
    (tmp_path / "c.toml").write_text(text)
    with pytest.raises(CampaignError) as exc:
        run(tmp_path / "c.toml")
    assert any(k == key for k, _, _ in exc.value.problems), exc.value.problems
    line = next(ln for ln in str(exc.value).splitlines() if ln.strip().startswith(key + " ="))
    assert value in line, str(exc.value)
    assert not (tmp_path / "out").exists()


def test_every_campaign_problem_at_once(tmp_path):
    write_bead_scene(tmp_path / "scenes" / "ring.toml")
    (tmp_path / "c.toml").write_text(_head(measure="campaign_fixtures:nope", base="missing.toml")
                                     + "[sweep]\nz_over_d = [1]\n")
    with pytest.raises(CampaignError) as exc:
        load_campaign(tmp_path / "c.toml")
    assert {k for k, _, _ in exc.value.problems} == {"campaign.measure", "campaign.base", "sweep.z_over_d"}


def test_invalid_expanded_scenes_refused_before_any_run(tmp_path):
    path = write_campaign(tmp_path, """
[[variant]]
name = "ok"
[[variant]]
name = "bad"
"domain.dd" = 1.0
"particle.center.7" = 1.0
[sweep]
x_over_d = [0.5, 0.95, -0.99]
""")
    with pytest.raises(SceneError) as exc:
        run(path)
    msg = str(exc.value)
    assert "5 of 6 run(s) invalid: 8 problem(s)" in msg.splitlines()[0]
    keys = [k for k, _, _ in exc.value.problems]
    assert "ok-x_over_d=0.95: particle.center" in keys and "ok-x_over_d=-0.99: particle.center" in keys
    assert "ok-x_over_d=0.5: particle.center" not in keys
    assert "  ok-x_over_d=0.95: particle.center = [57.0, 0.0, 0.0]: particle of radius" in msg
    assert "bad-x_over_d=0.5: particle.center.7 = 1.0: index 7 out of range" in msg
    assert "bad-x_over_d=0.5: domain.dd = 1.0: Extra inputs are not permitted" in msg
    # "ok": the walls twice; "bad": index and domain.dd thrice (a structural error hides the walls)
    assert len(exc.value.problems) == 2 + 3 + 3
    assert not (tmp_path / "out").exists() and executions(tmp_path / "out") == []


# --------------------------------------------------------------------------------------------------
# running, results, resume
def test_command_line_set_applies_last_gives_new_run_ids_and_refuses_swept_keys(tmp_path, capsys):
    assert parse_override("run.steps=70") == ("run.steps", 70)
    assert parse_override("particle.bending = 2.5") == ("particle.bending", 2.5)
    assert parse_override("solver.pair_precision=float32") == ("solver.pair_precision", "float32")  # bare string
    assert parse_override("particle.center=[1, 2, 3]") == ("particle.center", [1, 2, 3])
    for bad in ("run.steps", "=3"):
        with pytest.raises(ValueError, match="KEY=VALUE"):
            parse_override(bad)
    path = write_campaign(tmp_path, """
[profile.cpu]
"run.steps" = 50
""" + SWEEP)
    plain = load_campaign(path).expand("cpu")
    setc = load_campaign(path, overrides={"run.steps": 70, "particle.bending": 2.5})
    over = setc.expand("cpu")
    assert [s.label for s in over] == [s.label for s in plain] == LABELS
    # after the profile; the sweep points still differ; every run is a new run (id and folder)
    assert all(s.scene["run"]["steps"] == 70 and s.scene["particle"]["bending"] == 2.5 for s in over)
    assert len({s.run_id for s in over}) == 6 and not {s.run_id for s in over} & {s.run_id for s in plain}
    assert [s.scene["particle"]["center"] for s in over] == [s.scene["particle"]["center"] for s in plain]
    assert setc.to_dict()["overrides"] == {"run.steps": 70, "particle.bending": 2.5}
    res = run(setc)
    assert [r["steps"] for r in res.rows] == [70] * 6
    with pytest.raises(CampaignError) as exc:
        load_campaign(path, overrides={"external_force.F_g": 1e-3, "nokey": 1})
    keys = {k for k, _, _ in exc.value.problems}
    assert keys == {"--set external_force.F_g", "--set nokey"}
    # --report-only with the same --set finds those runs (and the report sees them); without it, none
    rep = write_campaign(tmp_path / "r", SWEEP, extra='report = "campaign_fixtures:report_ok"')
    run(rep, overrides={"run.steps": 70})
    assert report_campaign(rep, device="cpu", overrides={"run.steps": 70}).report["n_ok"] == 6
    with pytest.raises(CampaignError):
        report_campaign(rep, device="cpu")
    # the command line: a bad scene value is refused naming the key, before any run
    assert main([str(path), "--device", "cpu", "--executor", "local", "--no-progress",
                 "--set", "run.steps=-1"]) == 2
    assert "run.steps" in capsys.readouterr().err
    assert not (tmp_path / "out" / "runs").exists() or len(list((tmp_path / "out" / "runs").iterdir())) == 6


def test_run_writes_results_table_and_never_recomputes(tmp_path, capsys):
    path = write_campaign(tmp_path, SWEEP)
    res = run(path)
    out = tmp_path / "out"
    assert (res.output_dir, res.n_done, res.n_skipped, res.n_failed) == (out, 6, 0, 0)
    printed = capsys.readouterr().out
    assert "estimated: 0.6 s of compute for 6 run(s)" in printed  # fixture estimate: 1 ms per step
    assert all(f"{lab}: ok in" in printed for lab in LABELS)
    assert [r["label"] for r in res.rows] == LABELS
    r0 = res.rows[0]
    assert list(r0) == ["run_id", "label", "variant", "x_over_d", "external_force.F_g", "x_c", "F_g", "steps",
                        "value", "kind", "moved", "wall_seconds", "device", "status", "error"]
    assert (r0["x_c"], r0["F_g"], r0["steps"], r0["kind"], r0["moved"], r0["status"]) == (
        15.0, 1e-4, 100, "ring", True, "ok")
    assert r0["value"] == pytest.approx(15.0 * 1e-4 + 100 / 60)
    assert load_table(out) == res.rows
    units_line, header = (out / "campaign.csv").read_text().splitlines()[:2]
    assert header == ",".join(r0)
    # one unit per column: text "1", a derived key's and a scene key's own, the measure's UNITS,
    # "unknown" for its undeclared number, seconds of wall time
    assert units_line == "# units: 1,1,1,1,F,L,F,1,unknown,1,1,s,1,1,1"
    assert load_units(out) == dict(zip(r0, units_line[len("# units: "):].split(",")))
    spec = load_campaign(path).expand("cpu")[3]
    rec = json.loads((spec.run_dir / "result.json").read_text())
    assert {k: rec[k] for k in ("run_id", "label", "variant", "sweep", "status", "device", "error")} == {
        "run_id": spec.run_id, "label": spec.label, "variant": "", "device": "cpu", "error": "",
        "sweep": {"x_over_d": 0.5, "external_force.F_g": -1e-4}, "status": "ok"}
    assert rec["result"]["x_c"] == 30.0 and rec["wall_seconds"] >= 0 and rec["host"]
    assert sorted(p.name for p in spec.run_dir.iterdir()) == ["measured.json", "result.json"]
    meta = json.loads((out / "campaign.json").read_text())
    assert meta["campaign"]["base"]["scene"]["particle"]["kind"] == "ring"  # base inlined
    assert [r["label"] for r in meta["runs"]] == LABELS
    assert meta["runs"][3]["run_dir"] == f"runs/{spec.run_dir.name}"
    assert len(executions(out)) == 6

    again = run(path)
    assert (again.n_done, again.n_skipped, again.n_failed) == (0, 6, 0)
    assert len(executions(out)) == 6 and again.rows == res.rows

    # a run dir left by a killed run (no result.json) is wiped and redone; the others are kept
    (spec.run_dir / "result.json").unlink()
    (spec.run_dir / "junk.bin").write_bytes(b"partial")
    third = run(path, executor="processes", workers=1)
    assert (third.n_done, third.n_skipped) == (1, 5)
    assert executions(out).count(spec.run_dir.name) == 2 and len(executions(out)) == 7
    assert not (spec.run_dir / "junk.bin").exists()
    assert comparable(third.rows) == comparable(res.rows)


def test_failing_measure_is_recorded_and_the_campaign_goes_on(tmp_path):
    path = write_campaign(tmp_path, SWEEP, measure="campaign_fixtures:measure_failing")
    res = run(path)
    out = tmp_path / "out"
    assert (res.n_done, res.n_failed) == (6, 3)
    bad = [r for r in res.rows if r["external_force.F_g"] < 0]
    good = [r for r in res.rows if r["external_force.F_g"] > 0]
    assert all(r["status"] == "failed" for r in bad) and all(r["status"] == "ok" for r in good)
    assert bad[0]["error"] == "ValueError: negative force not supported here: F_g = -0.0001"
    assert all(r["x_c"] != r["x_c"] and r["extra"] != r["extra"] for r in bad)  # NaN: no result
    assert [r["extra"] for r in good] == [2e-4] * 3
    spec = load_campaign(path).expand("cpu")[1]
    rec = json.loads((spec.run_dir / "result.json").read_text())
    assert rec["status"] == "failed" and "raise ValueError" in rec["traceback"] and rec["result"] == {}

    assert run(path).n_done == 0 and len(executions(out)) == 6        # failed runs are not retried...
    retry = run(path, retry_failed=True)                              # ...unless asked
    assert (retry.n_done, retry.n_skipped, retry.n_failed) == (3, 3, 3)
    assert sorted(executions(out)[6:]) == sorted(p.name for p in out.glob("runs/*-F_g=-0.0001-*"))


def test_bad_result_is_a_failed_run(tmp_path):
    res = run(write_campaign(tmp_path, "[sweep]\nx_over_d = [0.5]\n",
                             measure="campaign_fixtures:measure_bad_result"))
    assert res.n_failed == 1
    assert res.rows[0]["error"] == "TypeError: result field 'x_c' = [1.0, 2.0]: expected str, int, float or bool"


def _kill_and_resume(tmp_path, executor):
    path = write_campaign(tmp_path, SWEEP)
    reference = run(path, output=tmp_path / "reference")
    out = tmp_path / "out"
    code = (f"from validation.campaigns import run_campaign; run_campaign({str(path)!r}, device='cpu', "
            f"executor={executor!r}, workers=2, progress=False)")
    env = dict(os.environ, CAMPAIGN_FIXTURE_SLEEP="0.5")
    with open(tmp_path / "child.log", "w") as log:
        proc = subprocess.Popen([sys.executable, "-c", code], env=env, stdout=log, stderr=subprocess.STDOUT,
                                start_new_session=True)  # its own process group: workers die with it
        try:
            deadline = time.monotonic() + 60
            while len(list(out.glob("runs/*/result.json"))) < 2:
                assert proc.poll() is None, (tmp_path / "child.log").read_text()
                assert time.monotonic() < deadline, "no run finished in 60 s"
                time.sleep(0.02)
        finally:
            os.killpg(proc.pid, signal.SIGKILL)
            proc.wait()
            time.sleep(0.3)  # the pool's workers die with the group; let the kernel finish them
    finished = {p.parent.name: p.read_bytes() for p in out.glob("runs/*/result.json")}
    assert 2 <= len(finished) < 6
    for name, data in finished.items():
        assert json.loads(data)["status"] == "ok"                          # complete, never truncated
    assert not (out / "campaign.csv").exists() and not (out / "campaign.h5").exists()
    started = executions(out)

    resumed = run(path)
    assert (resumed.n_skipped, resumed.n_done, resumed.n_failed) == (len(finished), 6 - len(finished), 0)
    log = executions(out)
    for name, data in finished.items():
        assert log.count(name) == 1                                        # never redone
        assert (out / "runs" / name / "result.json").read_bytes() == data
    assert set(log) == {s.run_dir.name for s in load_campaign(path).expand("cpu")}
    assert len(log) == len(started) + 6 - len(finished)
    assert not list(out.glob("runs/*/partial.txt")) and not list(out.rglob(".*tmp-*"))
    assert comparable(resumed.rows) == comparable(reference.rows)
    assert comparable(load_table(out)) == comparable(load_table(tmp_path / "reference"))


def test_sigkill_mid_run_then_resume_redoes_nothing_finished(tmp_path):
    _kill_and_resume(tmp_path, "local")


def test_sigkill_of_a_process_pool_campaign(tmp_path):
    _kill_and_resume(tmp_path, "processes")


def test_report_hook_runs_after_the_table(tmp_path, capsys):
    path = write_campaign(tmp_path, SWEEP + '[report]\nx = "x_c"\n', extra='report = "campaign_fixtures:report_ok"')
    res = run(path)
    assert res.report == {"n_ok": 6, "device": "cpu", "sweep": ["x_over_d", "external_force.F_g"],
                          "options": {"x": "x_c"}}
    assert (tmp_path / "out" / "report.txt").read_text().split() == LABELS
    assert run(path, report=False).report is None
    bad = write_campaign(tmp_path / "b", SWEEP, extra='report = "campaign_fixtures:report_failing"')
    res = run(bad)
    assert res.report_error == "RuntimeError: the report broke" and len(load_table(res.output_dir)) == 6
    assert "report campaign_fixtures:report_failing failed" in capsys.readouterr().err
    assert main([str(bad), "--device", "cpu", "--executor", "local", "--no-progress"]) == 1
    assert main([str(bad), "--device", "cpu", "--no-report"]) == 0
    (tmp_path / "b" / "campaign.toml").write_text(
        _head(extra='report = "campaign_fixtures:nothing_here"') + SWEEP)
    with pytest.raises(CampaignError, match="campaign.report"):
        load_campaign(tmp_path / "b" / "campaign.toml")


# --------------------------------------------------------------------------------------------------
# executors
@pytest.mark.parametrize("executor", ["processes", "dask"])
def test_executors_give_the_same_table_as_local(tmp_path, executor):
    if executor == "dask":
        pytest.importorskip("distributed")
    path = write_campaign(tmp_path, SWEEP, measure="campaign_fixtures:measure_failing")
    local = run(path, output=tmp_path / "local")
    other = run(path, executor=executor, workers=2, output=tmp_path / executor)
    assert (other.n_done, other.n_failed) == (6, 3)
    assert comparable(other.rows) == comparable(local.rows)
    assert comparable(load_table(tmp_path / executor)) == comparable(local.rows)

    def csv_without_wall(d):
        lines = (d / "campaign.csv").read_text().splitlines()[1:]  # after the units line
        i = lines[0].split(",").index("wall_seconds")
        return [",".join(c for j, c in enumerate(ln.split(",")) if j != i) for ln in lines]

    assert csv_without_wall(tmp_path / executor) == csv_without_wall(tmp_path / "local")


def test_dask_missing_names_the_extra(tmp_path, monkeypatch):
    monkeypatch.setitem(sys.modules, "distributed", None)  # import distributed -> ImportError
    with pytest.raises(ExecutorUnavailable, match=r"pip install \.\[distributed\]"):
        run(write_campaign(tmp_path, "[sweep]\nx_over_d = [0.5]\n"), executor="dask")
    assert not (tmp_path / "out").exists()
    with pytest.raises(CampaignError, match="unknown executor"):
        run(tmp_path / "campaign.toml", executor="slurm")


# --------------------------------------------------------------------------------------------------
# command line
def test_cli_dry_run_and_exit_codes(tmp_path, capsys):
    path = write_campaign(tmp_path, SWEEP)
    out = tmp_path / "out"
    assert main([str(path), "--device", "cpu", "--dry-run"]) == 0
    text = capsys.readouterr().out
    assert all(lab in text for lab in LABELS) and "0 done, 0 failed, 6 to run" in text and "estimated:" in text
    assert not out.exists()

    parser = argparse.ArgumentParser(prog="lbib")
    add_cli(parser.add_subparsers(dest="command", required=True))
    args = parser.parse_args(["campaign", str(path), "--device", "cpu", "--executor", "local", "--no-progress"])
    assert args.func(args) == 0 and len(executions(out)) == 6
    assert main([str(path), "--device", "cpu", "--dry-run"]) == 0
    assert "6 done, 0 failed, 0 to run" in capsys.readouterr().out

    failing = write_campaign(tmp_path / "f", SWEEP, measure="campaign_fixtures:measure_failing")
    assert main([str(failing), "--device", "cpu", "--executor", "local", "--no-progress"]) == 1

    (tmp_path / "bad.toml").write_text(_head() + "[sweep]\nz_over_d = [0.5]\n")
    capsys.readouterr()
    assert main([str(tmp_path / "bad.toml"), "--device", "cpu"]) == 2
    err = capsys.readouterr().err
    assert "sweep.z_over_d = [0.5]: unknown derived key" in err and "Traceback" not in err
    (tmp_path / "bad.toml").write_text(_head(base="scenes/ring.toml") + "[sweep]\nx_over_d = [0.99]\n")
    write_bead_scene(tmp_path / "scenes" / "ring.toml")
    assert main([str(tmp_path / "bad.toml"), "--device", "cpu", "--dry-run"]) == 2
    assert "x_over_d=0.99: particle.center = [59.4, 0.0, 0.0]" in capsys.readouterr().err


def test_module_entry_point_and_light_import(tmp_path):
    path = write_campaign(tmp_path, SWEEP)
    for module in ("validation.campaigns", "validation.campaign"):  # the package, and the module re-exporting it
        p = subprocess.run([sys.executable, "-m", module, str(path), "--device", "cpu", "--dry-run"],
                           capture_output=True, text=True, cwd=ROOT, timeout=60)
        assert p.returncode == 0 and "6 to run" in p.stdout, p.stderr
    # dask is the one optional dependency: imported where an executor needs it, never by the package
    p = subprocess.run([sys.executable, "-c", "import sys, validation.campaigns, validation.campaign; "
                        "print(sorted(m for m in ('dask', 'distributed') if m in sys.modules))"],
                       capture_output=True, text=True, timeout=60)
    assert p.stdout.strip() == "[]", p.stderr


def test_profile_sweep_replaces_the_swept_values_on_that_device_kind(tmp_path):
    """[profile.cuda.sweep] gives a GPU more points; the cpu expansion keeps [sweep]'s; a profile
    sweep key that [sweep] does not have is refused before anything runs."""
    from validation.campaigns import CampaignError, load_campaign
    base = tmp_path / "b.toml"
    base.write_text('[domain]\nwalls = "two"\nd = 60.0\n[particle]\nkind = "ring"\n[solver]\nkind = "bead"\n'
                    '[run]\nsteps = 10\n')
    f = tmp_path / "c.toml"
    f.write_text('[campaign]\nname = "c"\nmeasure = "campaign_fixtures:measure_ok"\nbase = "b.toml"\n'
                 '[profile.cuda.sweep]\nx_over_d = [0.1, 0.2, 0.3]\n[sweep]\nx_over_d = [0.5]\n')
    c = load_campaign(f)
    assert c.points("cpu") == [{"x_over_d": 0.5}]
    assert c.points("cuda") == [{"x_over_d": v} for v in (0.1, 0.2, 0.3)]
    specs = c.expand("cpu")
    assert [s.scene["particle"]["center"][0] for s in specs] == [30.0]
    f.write_text(f.read_text().replace("[profile.cuda.sweep]\nx_over_d", "[profile.cuda.sweep]\ny_over_d"))
    with pytest.raises(CampaignError, match=r"profile.cuda.sweep.y_over_d"):
        load_campaign(f)


def test_every_invocation_is_logged_with_device_and_wall_time(tmp_path):
    """history.json keeps where and how long each part of a campaign ran: a first invocation runs
    everything, a second one skips it all; both are recorded."""
    import json
    path = write_campaign(tmp_path, SWEEP)
    res = run(path)
    run(path)
    hist = json.loads((res.output_dir / "history.json").read_text())
    assert [(h["n_done"], h["n_skipped"], h["device"]) for h in hist] == [(6, 0, "cpu"), (0, 6, "cpu")]
    assert hist[0]["device_name"] and hist[0]["wall_seconds"] > 0 and hist[0]["executor"] == "local"
