"""Scenarios and studies: the command line's numbers bit for bit, from files and dicts."""

import json
import sys

import numpy as np
import pytest

import mmcsim

if sys.version_info >= (3, 11):
    import tomllib
else:  # pragma: no cover
    tomllib = pytest.importorskip("tomli")


def scenario_text(repo):
    """MODIS-T on the 655-mode EOS A-1 model, 30 s at 10 ms: the report's case, short."""
    return f"""
name = "MODIS-T, short"
model = {json.dumps(str(repo / "scenarios/eos-a1/model"))}
dt = 0.01
duration = 30.0
windows = [1.0, 9.0]

[[disturbances]]
input = "modis_t_roll_torque"
profile = {{ type = "modis_t", inertia_kg_m2 = 1.648659, accel_s = 0.5 }}

[acs]

[mmc]
compensation = "mmc"
predictor_modes = "rigid+22"
lag_rate = 5.0
"""


@pytest.fixture(scope="module")
def scenario(repo, tmp_path_factory, cli):
    d = tmp_path_factory.mktemp("scenario")
    path = d / "scenario.toml"
    path.write_text(scenario_text(repo))
    cli("run", path, "--out", d / "cli", "--history-every", "5")
    return path, d / "cli"


def read_csv(path):
    lines = path.read_text().splitlines()
    return lines[0].split(","), np.array([[float(x) for x in ln.split(",")] for ln in lines[1:]])


def check_against_cli(result, cli_dir):
    ref = json.loads((cli_dir / "jitter.json").read_text())
    got = dict(result.jitter)
    ref.pop("scenario"), got.pop("scenario")
    assert got == ref  # every number, bit for bit (JSON floats read back exactly)
    assert result.table == (cli_dir / "jitter.txt").read_text()
    header, rows = read_csv(cli_dir / "histories.csv")
    unc, comp = result.histories["uncompensated"], result.histories["compensated"]
    np.testing.assert_array_equal(unc["t"], rows[:, 0])
    np.testing.assert_array_equal(comp["t"], rows[:, 0])
    for k, col in enumerate(header[1:], start=1):
        name, unit = col[:-1].split("[")
        if name.endswith("_uncompensated"):
            h, name = unc, name[: -len("_uncompensated")]
        else:
            h = comp
        assert h["units"][name] == unit
        np.testing.assert_array_equal(h[name], rows[:, k], err_msg=col)


def test_run_scenario_from_a_file_equals_mmcsim_run(scenario):
    path, cli_dir = scenario
    r = mmcsim.run_scenario(path, history_every=5)
    check_against_cli(r, cli_dir)
    assert r.jitter["axes"][0]["compensated"] is not None


def test_run_scenario_from_a_dict_equals_mmcsim_run(scenario):
    path, cli_dir = scenario
    d = tomllib.loads(path.read_text())
    seen = []
    r = mmcsim.run_scenario(d, history_every=5, progress=lambda *a: seen.append(a))
    check_against_cli(r, cli_dir)
    assert seen[-1] == (3000, 3000, "steps")


def test_scenario_dict_errors_name_the_field(scenario):
    d = tomllib.loads(scenario[0].read_text())
    d["dt"] = -1.0
    with pytest.raises(mmcsim.MmcError) as e:
        mmcsim.run_scenario(d)
    assert "<dict>" in e.value.field and "dt" in e.value.field, e.value.field
    assert "\n" not in str(e.value) and e.value.exit_code == 2
    d["dt"] = 0.01
    d["windows"] = [1.0, object()]
    with pytest.raises(mmcsim.MmcError) as e:
        mmcsim.run_scenario(d)
    assert e.value.field == "scenario" and "windows[1]" in str(e.value)
    with pytest.raises(mmcsim.MmcError) as e:
        mmcsim.run_scenario(d, history_every=0)
    assert e.value.field == "history_every"


def study_text(scenario_path):
    return f"""
scenario = {json.dumps(str(scenario_path))}

[[study.sweep]]
parameter = "predictor_frequency_factor"
modes = "22"
start = 0.95
stop = 1.05
count = 3
"""


def test_study_equals_mmcsim_study(scenario, tmp_path, cli):
    spath = tmp_path / "study.toml"
    spath.write_text(study_text(scenario[0]))
    cli("study", spath, "--out", tmp_path / "cli")
    ref = (tmp_path / "cli/cases.csv").read_text()
    header, _ = read_csv(tmp_path / "cli/cases.csv")
    lines = ref.splitlines()[1:]
    for src, out in ((spath, "py_file"), (tomllib.loads(spath.read_text()), "py_dict")):
        cols = mmcsim.study(src, tmp_path / out, as_pandas=False)
        assert (tmp_path / out / "cases.csv").read_text() == ref
        assert list(cols) == header
        for k, name in enumerate(header):
            vals = [ln.split(",")[k] for ln in lines]
            if cols[name].dtype == np.float64:
                np.testing.assert_array_equal(cols[name], [float(v) for v in vals])
            else:
                assert list(cols[name]) == vals
        assert len(cols["case"]) == 3


def test_study_returns_a_dataframe_when_pandas_is_there(scenario, tmp_path):
    pd = pytest.importorskip("pandas")
    spath = tmp_path / "study.toml"
    spath.write_text(study_text(scenario[0]))
    df = mmcsim.study(spath, tmp_path / "out")
    assert isinstance(df, pd.DataFrame) and len(df) == 3


def test_study_option_errors(scenario, tmp_path):
    spath = tmp_path / "study.toml"
    spath.write_text(study_text(scenario[0]))
    for kwargs, field in [
        (dict(batch=0), "batch"),
        (dict(memory_gb=-1.0), "memory_gb"),
        (dict(require=["nonsense"]), None),
        (dict(shard="3/2"), None),
    ]:
        with pytest.raises(mmcsim.MmcError) as e:
            mmcsim.study(spath, tmp_path / "bad", as_pandas=False, **kwargs)
        if field is not None:
            assert e.value.field == field
        assert e.value.exit_code == 2 and "\n" not in str(e.value)


def test_gpu_info_lists_adapters_or_says_why_not():
    try:
        text = mmcsim.gpu_info()
    except mmcsim.MmcError as e:
        assert str(e) and "\n" not in str(e)
    else:
        assert isinstance(text, str) and text.strip()
