"""Models: loading, arrays, export, NASTRAN import, against the command line's files."""

import json

import numpy as np
import pytest

import mmcsim


def test_load_reads_the_example_model(repo):
    m = mmcsim.Model.load(repo / "scenarios/example")
    assert m.inputs == ["bus_torque", "instrument_torque"]
    assert m.outputs == ["bus_rotation", "boom_rotation", "panel_rotation", "instrument_rotation"]
    assert m.output_units == ["rad"] * 4
    n = m.n_modes
    assert m.omega.shape == (n,) and m.zeta.shape == (n,)
    assert m.phi_in.shape == (2, n) and m.phi_out.shape == (4, n)
    # The arrays are the file's (its frequencies are in rad/s: frequency_unit says so).
    with np.load(repo / "scenarios/example/model.npz") as z:
        np.testing.assert_array_equal(m.omega, z["frequency"])  # frequency_unit = "rad/s"
        np.testing.assert_array_equal(m.phi_out, z["phi_out"])


def test_from_arrays_round_trips_through_save_and_export(tmp_path, repo):
    m0 = mmcsim.Model.load(repo / "scenarios/example")
    m = mmcsim.Model.from_arrays(
        m0.omega, m0.zeta, m0.phi_in, m0.phi_out, m0.inputs,
        [(o, "rad") for o in m0.outputs], name="copy",
    )
    m.save(tmp_path / "saved")
    back = mmcsim.Model.load(tmp_path / "saved")
    for a in ("omega", "zeta", "phi_in", "phi_out"):
        np.testing.assert_array_equal(getattr(back, a), getattr(m0, a))
    assert back.name == "copy"
    m.export(tmp_path / "exp")
    with np.load(tmp_path / "exp/model.npz") as z:
        np.testing.assert_array_equal(z["phi_in"], m0.phi_in)
        np.testing.assert_array_equal(z["omega"], m0.omega)
    meta = json.loads((tmp_path / "exp/model.json").read_text())
    assert "bus_torque" in json.dumps(meta)


def test_export_equals_the_command_lines_export(tmp_path, repo, cli):
    m = mmcsim.Model.load(repo / "scenarios/example")
    m.export(tmp_path / "py")
    cli("model", "export", repo / "scenarios/example", "--out", tmp_path / "cli")
    with np.load(tmp_path / "py/model.npz") as a, np.load(tmp_path / "cli/model.npz") as b:
        assert sorted(a.files) == sorted(b.files)
        for k in a.files:
            np.testing.assert_array_equal(a[k], b[k])


@pytest.mark.parametrize(
    "kwargs, field",
    [
        (dict(omega=np.ones((2, 2))), "omega"),
        (dict(phi_in=np.ones((1, 2))), "phi_in"),
        (dict(phi_out=np.ones(3)), "phi_out"),
        (dict(zeta=np.array([0.01, 1j])), "zeta"),
        (dict(omega=np.array([1.0, np.nan, 3.0])), "Model.from_arrays"),
        (dict(inputs=[3]), "inputs"),
    ],
)
def test_from_arrays_rejects_bad_arrays_naming_the_argument(kwargs, field):
    args = dict(
        omega=[1.0, 2.0, 3.0], zeta=[0.01] * 3, phi_in=np.ones((1, 3)), phi_out=np.ones((2, 3)),
        inputs=["u"], outputs=["a", "b"],
    )
    args.update(kwargs)
    with pytest.raises(mmcsim.MmcError) as e:
        mmcsim.Model.from_arrays(**args)
    assert e.value.field is not None and field in e.value.field, (e.value.field, str(e.value))
    assert "\n" not in str(e.value)
    assert e.value.exit_code == 2


def test_load_of_a_missing_model_names_the_file(tmp_path):
    with pytest.raises(mmcsim.MmcError) as e:
        mmcsim.Model.load(tmp_path / "nothing")
    assert "nothing" in e.value.field


BEAM_DOFS = """
[[dof]]
name = "tip_force_y"
grid = 11
component = "T2"
kind = "input"

[[dof]]
name = "tip_y"
grid = 11
component = "T2"
kind = "output"

[[dof]]
name = "mid_rz"
grid = 6
component = "R3"
kind = "output"
"""


def test_import_nastran_equals_the_command_lines_import(tmp_path, repo, cli):
    f06 = repo / "tests/data/nastran/beam_modes.f06"
    dofs = tmp_path / "dofs.toml"
    dofs.write_text(BEAM_DOFS)
    m = mmcsim.Model.import_nastran(f06, dofs, 0.02)
    assert "mode" in m.import_report.lower()
    cli("model", "import-nastran", f06, "--dofs", dofs, "--damping", "0.02", "--out", tmp_path / "cli")
    ref = mmcsim.Model.load(tmp_path / "cli")
    for a in ("omega", "zeta", "phi_in", "phi_out"):
        np.testing.assert_array_equal(getattr(m, a), getattr(ref, a))
    assert m.inputs == ["tip_force_y"] and m.outputs == ["tip_y", "mid_rz"]
    np.testing.assert_array_equal(m.zeta, np.full(m.n_modes, 0.02))


def test_import_nastran_errors_name_the_file(tmp_path, repo):
    dofs = tmp_path / "dofs.toml"
    dofs.write_text(BEAM_DOFS.replace("grid = 6", "grid = 99999"))
    with pytest.raises(mmcsim.MmcError) as e:
        mmcsim.Model.import_nastran(repo / "tests/data/nastran/beam_modes.f06", dofs, 0.02)
    assert e.value.field is not None
    assert "\n" not in str(e.value)
