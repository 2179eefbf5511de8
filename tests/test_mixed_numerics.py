"""analyze and reproduce refuse to pool logs made under different numerics versions into one
statistic (one line naming two of them); --allow-mixed pools them anyway."""

import pytest

from torobo_sim.analysis import synthetic
from torobo_sim.analysis.inputs import MixedNumerics, check_numerics, load_runs
from torobo_sim.cli import main
from torobo_sim.logs.provenance import provenance_record
from conftest import STUDY


@pytest.fixture(scope="module")
def mixed(tmp_path_factory):
    d = tmp_path_factory.mktemp("mixed") / "runs"
    logs = synthetic.write_experiment(d, models=2, tasks=(STUDY["task1"],), steps=300)
    old = logs[0]  # the same run, made under numerics version 0
    synthetic.write_simulated(old, STUDY["task1"], "pfsm_seed0", "adaptive", steps=300, force=True,
                              provenance={**provenance_record(), "numerics_version": "0"})
    return d, old, logs[1]


def test_check_numerics_names_two_logs():
    check_numerics([("a.mcap", "1"), ("b.mcap", "1")])
    with pytest.raises(MixedNumerics, match=r"^a\.mcap: numerics version 1, b\.mcap: numerics version unknown: "):
        check_numerics([("a.mcap", "1"), ("b.mcap", "unknown"), ("c.mcap", "1")])
    check_numerics([("a.mcap", "1"), ("b.mcap", "unknown")], allow_mixed=True)


def test_load_runs_refuses_a_mixed_set(mixed):
    d, old, _ = mixed
    with pytest.raises(MixedNumerics, match=f"{old}: numerics version 0, .*: numerics version 1"):
        load_runs([d], states=False)
    assert {r.numerics for r in load_runs([d], states=False, allow_mixed=True)} == {"0", "1"}


@pytest.mark.parametrize("command", ["analyze", "reproduce"])
def test_analyze_and_reproduce_refuse_then_allow_mixed(mixed, tmp_path, capsys, command):
    d, old, _ = mixed
    argv = [command, str(d), "--out", str(tmp_path / "out")] + (["--allow-incomplete"] if command == "reproduce" else [])
    assert main(argv) == 2
    err = [line for line in capsys.readouterr().err.splitlines() if line.strip()]
    assert len(err) == 1 and f"{old}: numerics version 0" in err[0] and "--allow-mixed" in err[0]
    assert not (tmp_path / "out").exists()
    assert main(argv + ["--allow-mixed"]) == 0
