"""The hook registry (validation.campaigns.hooks): a campaign file names only registered code.

``measure``/``report`` outside the registry (``os:system``) are refused by load_campaign before
anything is imported or run, naming the key and the value; the project's hooks and every campaign
file of campaigns/ load, by "module:function" or short name; plugins (``plugins=``,
SOFTMIGRATION_PLUGINS, entry points) make other hooks legal, also in the worker processes.
"""
import os
import subprocess
import sys
import tomllib
from pathlib import Path

import pytest

from campaign_fixtures import PLUGINS, executions, write_campaign
from validation.campaigns import CampaignError, RunSpec, execute_run, load_campaign, main, run_campaign
from validation.campaigns import hooks
from validation.campaigns.executors import batch_measure

TESTS = Path(__file__).resolve().parent
ROOT = TESTS.parent
SWEEP = '[sweep]\nx_over_d = [0.25, 0.5]\n'


@pytest.fixture(autouse=True)
def _env(monkeypatch):
    """No plugins from the caller's environment; child processes import campaign_fixtures."""
    monkeypatch.delenv(hooks.PLUGINS_ENV, raising=False)
    monkeypatch.setenv("PYTHONPATH", os.pathsep.join(filter(None, [str(TESTS), os.environ.get("PYTHONPATH")])))


@pytest.fixture
def probe(tmp_path, monkeypatch):
    """A module ``hook_probe`` whose import writes ``imported.txt``: proves that a refused hook is
    never imported (hence never run)."""
    (tmp_path / "hook_probe.py").write_text(
        "from pathlib import Path\n"
        f"Path({str(tmp_path / 'imported.txt')!r}).write_text('imported')\n"
        "def run(scene, run_dir, device):\n    return {'x': 1.0}\n")
    monkeypatch.syspath_prepend(str(tmp_path))
    monkeypatch.delitem(sys.modules, "hook_probe", raising=False)
    return tmp_path / "imported.txt"


def _problem(exc, key):
    return next((v, r) for k, v, r in exc.value.problems if k == key)


# --------------------------------------------------------------------------------------------------
# refusals
@pytest.mark.parametrize("key", ["measure", "report"])
def test_os_system_is_refused_naming_key_and_value(tmp_path, key):
    extra = 'report = "os:system"' if key == "report" else ""
    path = write_campaign(tmp_path, SWEEP, measure="os:system" if key == "measure" else "measure_run",
                          extra=extra)
    with pytest.raises(CampaignError) as exc:
        load_campaign(path)
    value, reason = _problem(exc, f"campaign.{key}")
    assert value == "os:system"
    assert reason.startswith(f"not a registered {key} (registered: ")
    names = hooks.MEASURES if key == "measure" else hooks.REPORTS
    assert all(n in reason for n in names) and "--plugin" in reason and hooks.ENTRY_POINT_GROUPS[key] in reason
    assert f"  campaign.{key} = 'os:system': not a registered {key} (registered: " in str(exc.value)
    with pytest.raises(CampaignError):
        run_campaign(path, device="cpu", executor="local", progress=False)
    assert not (tmp_path / "out").exists()


def test_a_refused_hook_is_never_imported(tmp_path, probe, capsys):
    path = write_campaign(tmp_path, SWEEP, measure="hook_probe:run", extra='report = "hook_probe:run"')
    with pytest.raises(CampaignError) as exc:
        load_campaign(path)
    assert {k for k, _, _ in exc.value.problems} == {"campaign.measure", "campaign.report"}
    assert main([str(path), "--device", "cpu", "--dry-run"]) == 2
    assert "campaign.measure = 'hook_probe:run': not a registered measure" in capsys.readouterr().err
    assert not probe.exists() and "hook_probe" not in sys.modules
    # a measure of the wrong kind, and a name with no module, are refused too
    for measure in ("campaign_report", "validation.analysis.reports:campaign_report", "system", "os.system"):
        with pytest.raises(CampaignError, match="not a registered measure"):
            load_campaign(write_campaign(tmp_path, SWEEP, measure=measure))


def test_workers_and_python_built_campaigns_refuse_unregistered_measures(tmp_path, probe):
    """A RunSpec or a Campaign built in Python does not get around the registry: the worker records
    the run as failed without importing the measure; expand refuses before anything runs."""
    spec = RunSpec(index=0, run_id="0" * 16, label="x", variant="", sweep={}, scene={},
                   run_dir=tmp_path / "runs" / "x", measure="hook_probe:run", device="cpu")
    rec = execute_run(spec)
    assert rec["status"] == "failed" and "not a registered measure" in rec["error"]
    assert batch_measure("hook_probe:run") is None
    camp = load_campaign(write_campaign(tmp_path, SWEEP, measure="measure_run"))
    camp.measure = "hook_probe:run"
    with pytest.raises(CampaignError, match="campaign.measure = 'hook_probe:run': not a registered"):
        camp.expand("cpu")
    assert not probe.exists()
    # with the plugin the same spec runs
    rec = execute_run(RunSpec(**{**spec.__dict__, "plugins": ("hook_probe:run",)}))
    assert rec["status"] == "ok" and rec["result"] == {"x": 1.0} and probe.exists()


def test_a_one_particle_measure_is_refused_on_a_scene_of_several(tmp_path, capsys):
    """measure_run reads one particle's trajectory: a base scene with [[particles]] is refused by
    load_campaign, the CLI's --dry-run (exit 2) and expand, naming campaign.measure, before any run."""
    base = ROOT / "scenes" / "two_capsules_shear_bead.toml"
    assert hooks.SEVERAL_PARTICLES < set(hooks.MEASURES.values())
    assert all(hooks.reads_one_particle(t) for t in hooks.MEASURES.values() if t not in hooks.SEVERAL_PARTICLES)
    for measure in ("measure_run", "measure_equilibrium"):
        path = write_campaign(tmp_path, "[sweep]\nrepeat = [0, 1]\n", measure=measure, base=base)
        with pytest.raises(CampaignError) as exc:
            load_campaign(path)
        value, reason = _problem(exc, "campaign.measure")
        assert value == measure and [k for k, _, _ in exc.value.problems] == ["campaign.measure"]
        assert f"{hooks.MEASURES[measure]} reads one particle's trajectory" in reason
        assert f"'particles' of the base scene {base} holds 2 ([[particles]])" in reason
    assert main([str(path), "--device", "cpu", "--dry-run"]) == 2
    assert "campaign.measure = 'measure_equilibrium': validation.analysis.vm:measure_equilibrium reads one " \
           "particle's trajectory" in capsys.readouterr().err
    # a plugin's measure is its author's to check: loaded, expanded; the built-in one is refused by expand
    path = write_campaign(tmp_path, "[sweep]\nrepeat = [0, 1]\n", base=base)
    camp = load_campaign(path, plugins=["campaign_fixtures:measure_ok"])
    assert [len(s.scene["particles"]) for s in camp.expand("cpu")] == [2, 2]
    camp.measure = "measure_run"
    with pytest.raises(CampaignError) as exc:
        camp.expand("cpu")
    assert [(k, v) for k, v, _ in exc.value.problems] == [("campaign.measure", hooks.MEASURES["measure_run"])] * 2
    assert "'particles' of run 'repeat=1' holds 2" in exc.value.problems[1][2]
    assert not (tmp_path / "out").exists()


def test_malformed_or_unimportable_plugins_are_campaign_problems(tmp_path, monkeypatch):
    path = write_campaign(tmp_path, SWEEP, measure="no_such_module_xyz:measure")
    with pytest.raises(CampaignError) as exc:
        load_campaign(path, plugins=["no_such_module_xyz:measure", "os.system"])
    assert _problem(exc, "plugins") == ("os.system", "a plugin is 'module:function'")
    value, reason = _problem(exc, "campaign.measure")
    assert reason.startswith("cannot import no_such_module_xyz:measure: ModuleNotFoundError")
    monkeypatch.setenv(hooks.PLUGINS_ENV, "campaign_fixtures:measure_ok, bad plugin")
    with pytest.raises(CampaignError) as exc:
        load_campaign(write_campaign(tmp_path, SWEEP))
    assert _problem(exc, hooks.PLUGINS_ENV) == ("bad plugin", "a plugin is 'module:function'")


# --------------------------------------------------------------------------------------------------
# what is registered
def test_the_registry_holds_the_projects_hooks():
    assert hooks.MEASURES["measure_run"] == "validation.analysis.vm:measure_run"
    assert hooks.MEASURES["measure_equilibrium"] == "validation.analysis.vm:measure_equilibrium"
    assert set(hooks.REPORTS.values()) >= {
        "validation.analysis.reports:campaign_report", "validation.analysis.reports:curves_report",
        "validation.analysis.reports:trajectories_report", "validation.analysis.reports:equilibrium_report",
        "validation.analysis.regime:regime_report", "validation.analysis.regime:sizes_report"}
    for table in (hooks.MEASURES, hooks.REPORTS):
        for name, target in table.items():
            assert target.endswith(f":{name}")
            assert callable(hooks.import_target(target)[1])
    from validation.analysis import vm
    from validation.studies.separate import measures as separate
    assert {separate.MAP_MEASURE, separate.TRAJECTORY_MEASURE} <= set(hooks.MEASURES.values())
    # the batched form belongs to the registered measure, by either spelling
    assert batch_measure("validation.analysis.vm:measure_run") is vm.measure_run_batch
    assert batch_measure("measure_equilibrium") is vm.measure_equilibrium_batch
    assert batch_measure("measure_accuracy") is None and batch_measure("os:system") is None


def _campaign_files():
    files = sorted(ROOT.glob("campaigns/**/*.toml"))
    return [f for f in files if "campaign" in tomllib.loads(f.read_text())]


def test_every_campaign_file_in_campaigns_loads():
    files = _campaign_files()
    rel = {f.relative_to(ROOT).as_posix() for f in files}
    assert "campaigns/comparison_quick.toml" in rel and "campaigns/accuracy/shear_resolution.toml" in rel
    # campaigns/separate/ holds the separation designer's channel and population scenes, not campaigns
    others = {f.relative_to(ROOT).as_posix() for f in ROOT.glob("campaigns/**/*.toml")} - rel
    assert others and all(p.startswith("campaigns/separate/") for p in others)
    for f in files:
        camp = load_campaign(f)
        assert camp.measure in hooks.MEASURES.values(), f
        assert camp.report is None or camp.report in hooks.REPORTS.values(), f


def test_short_names_are_the_same_campaign(tmp_path):
    long = load_campaign(write_campaign(tmp_path / "a", SWEEP, measure="validation.analysis.vm:measure_run",
                                        extra='report = "validation.analysis.reports:campaign_report"'))
    short = load_campaign(write_campaign(tmp_path / "a", SWEEP, measure="measure_run", filename="short.toml",
                                         extra='report = "campaign_report"'))
    assert (short.measure, short.report) == ("validation.analysis.vm:measure_run", "validation.analysis.reports:campaign_report")
    assert [s.run_id for s in short.expand("cpu")] == [s.run_id for s in long.expand("cpu")]
    # a built-in name is never shadowed by a plugin's
    assert hooks.resolve("measure", "measure_run", ["other.module:measure_run"]) == "validation.analysis.vm:measure_run"


# --------------------------------------------------------------------------------------------------
# plugins
def test_plugins_argument_makes_a_fixture_hook_legal(tmp_path):
    path = write_campaign(tmp_path, SWEEP, extra='report = "report_ok"')
    with pytest.raises(CampaignError, match="campaign_fixtures:measure_ok': not a registered measure"):
        load_campaign(path)
    camp = load_campaign(path, plugins=["campaign_fixtures:measure_ok", "campaign_fixtures:report_ok"])
    assert (camp.measure, camp.report) == ("campaign_fixtures:measure_ok", "campaign_fixtures:report_ok")
    assert camp.plugins == ("campaign_fixtures:measure_ok", "campaign_fixtures:report_ok")
    assert camp.to_dict()["plugins"] == list(camp.plugins)
    # the spawn workers see no environment variable: the plugins travel with the runs
    res = run_campaign(camp, device="cpu", executor="processes", workers=2, progress=False)
    assert (res.n_done, res.n_failed, res.report["n_ok"]) == (2, 0, 2)
    assert len(executions(tmp_path / "out")) == 2


def test_short_names_of_plugins_and_ambiguity(tmp_path, monkeypatch):
    (tmp_path / "other_fixtures.py").write_text("def measure_ok(scene, run_dir, device):\n    return {}\n")
    monkeypatch.syspath_prepend(str(tmp_path))
    path = write_campaign(tmp_path, SWEEP, measure="measure_ok")
    assert load_campaign(path, plugins=["campaign_fixtures:measure_ok"]).measure == "campaign_fixtures:measure_ok"
    both = ["campaign_fixtures:measure_ok", "other_fixtures:measure_ok"]
    with pytest.raises(CampaignError, match="ambiguous measure name: campaign_fixtures:measure_ok, other_fixtures"):
        load_campaign(path, plugins=both)
    full = write_campaign(tmp_path, SWEEP, measure="other_fixtures:measure_ok", filename="full.toml")
    assert load_campaign(full, plugins=both).measure == "other_fixtures:measure_ok"


def test_environment_variable_plugins(tmp_path, monkeypatch):
    path = write_campaign(tmp_path, SWEEP, measure="measure_failing")
    monkeypatch.setenv(hooks.PLUGINS_ENV, " , ".join(PLUGINS))
    camp = load_campaign(path)
    assert camp.measure == "campaign_fixtures:measure_failing" and set(camp.plugins) == set(PLUGINS)
    p = subprocess.run([sys.executable, "-m", "validation.campaigns", str(path), "--device", "cpu", "--dry-run"],
                       capture_output=True, text=True, cwd=ROOT, timeout=60)
    assert p.returncode == 0 and "2 to run" in p.stdout, p.stderr
    monkeypatch.delenv(hooks.PLUGINS_ENV)
    p = subprocess.run([sys.executable, "-m", "validation.campaigns", str(path), "--device", "cpu", "--dry-run"],
                       capture_output=True, text=True, cwd=ROOT, timeout=60)
    assert p.returncode == 2 and "campaign.measure = 'measure_failing': not a registered measure" in p.stderr


def test_entry_points_of_installed_packages(tmp_path, monkeypatch):
    """An installed distribution's entry points in softmigration.measures / softmigration.reports
    register its hooks under their entry-point names."""
    dist = tmp_path / "site" / "fixture_hooks-1.0.dist-info"
    dist.mkdir(parents=True)
    (dist / "METADATA").write_text("Metadata-Version: 2.1\nName: fixture-hooks\nVersion: 1.0\n")
    (dist / "entry_points.txt").write_text(
        "[softmigration.measures]\nfixture_measure = campaign_fixtures:measure_ok\n"
        "[softmigration.reports]\nfixture_report = campaign_fixtures:report_ok\n")
    path = write_campaign(tmp_path, SWEEP, measure="fixture_measure", extra='report = "fixture_report"')
    with pytest.raises(CampaignError):
        load_campaign(path)
    monkeypatch.syspath_prepend(str(tmp_path / "site"))
    assert hooks.registered("measure")["fixture_measure"] == "campaign_fixtures:measure_ok"
    camp = load_campaign(path)
    assert (camp.measure, camp.report) == ("campaign_fixtures:measure_ok", "campaign_fixtures:report_ok")
    assert camp.plugins == ()
    assert load_campaign(write_campaign(tmp_path, SWEEP, filename="long.toml")).measure == "campaign_fixtures:measure_ok"
    with pytest.raises(CampaignError, match="not a registered measure"):  # a report entry point is no measure
        load_campaign(write_campaign(tmp_path, SWEEP, measure="fixture_report", filename="wrong.toml"))


def test_run_ids_and_old_hook_names_survive_the_move_into_sub_packages(tmp_path):
    """A run's id hashes its measure by the name it was first registered under: the ids of a
    campaign are those computed before validation was split into sub-packages (hard-coded here
    from that code), whether the file names the measure by its new or its former target, so an
    output folder made before resumes. The former targets still resolve. (The main job's bead runs
    have since stepped with Euler, a scene of their own: its file as it was then, with Heun, keeps
    the old id.)"""
    text = (ROOT / "campaigns" / "comparison_quick.toml").read_text()
    assert '"solver.integrator" = "euler"\n' in text
    then = tmp_path / "comparison_quick.toml"
    then.write_text(text.replace('"solver.integrator" = "euler"\n', "").replace('"../scenes/', f'"{ROOT}/scenes/'))
    old = load_campaign(then).expand("cpu")
    assert (old[-1].label, old[-1].run_id) == ("bead_blake-x_over_d=0.6-force_sign=1", "62785826eb09116f")
    specs = load_campaign(ROOT / "campaigns" / "comparison_quick.toml").expand("cpu")
    assert specs[-1].run_id != old[-1].run_id  # another scene, another id
    # the main job's first LBM run as it was then (BGK at tau = 2) is collision_probe's BGK run at
    # tau = 2; the main job's runs now use TRT, which is collision_probe's TRT run: the id hashes
    # the scene and the measure, not the campaign or the label
    probe = {s.label: s.run_id for s in load_campaign(ROOT / "campaigns" / "collision_probe.toml").expand("cpu")}
    assert probe["bgk-tau=2.0-shear_modulus=0.015-bending=0.00375-volume_modulus=0.15-F_g=-0.006"] == "67b3a05eb80ad2e5"
    assert specs[0].label == "lbm_surface-x_over_d=0.2-force_sign=-1"
    assert specs[0].run_id == probe["trt-tau=2.0-shear_modulus=0.015-bending=0.00375-volume_modulus=0.15-F_g=-0.006"]
    acc = load_campaign(ROOT / "campaigns" / "accuracy" / "shear_resolution.toml").expand("cpu")
    assert (acc[0].run_id, acc[-1].run_id) == ("56619ff4e4220f29", "82189ef4c605a959")
    for old, new in hooks.ALIASES.items():
        kind = "measure" if ":measure_" in old else "report"
        assert hooks.resolve(kind, old) == new and hooks.run_identity(new) == old
        hooks.import_target(new)
