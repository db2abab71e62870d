"""The report's MODIS-T table from Python (docs/python.md): uncompensated, and compensated
with predictor modes rigid, rigid+22 and all; printed beside the report's values and plotted
with matplotlib when it is installed.

    python python/examples/modis_t_table.py [--quick] [--out modis_t_table.svg]

--quick runs at a 10 ms step instead of the scenario's 2 ms (five times fewer steps; the
values move by at most 1 in the fourth digit: 30 s on 2 busy cores).
"""

import argparse
import sys
from pathlib import Path

import mmcsim

if sys.version_info >= (3, 11):
    import tomllib
else:
    import tomli as tomllib

ROOT = Path(__file__).resolve().parents[2]
SCENARIO = ROOT / "scenarios/eos-a1/modis_t.toml"
# The EOS A-1 report's MODIS-T table, arcsec (docs/reproduction.md).
REPORT = {
    "uncompensated": [0.4698, 1.005, 1.945, 2.498],
    "rigid": [0.4159, 0.696, 0.6984, 0.6984],
    "rigid+22": [0.0866, 0.1438, 0.1492, 0.1492],
    "all": [0.0842, 0.1421, 0.1458, 0.1458],
}


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--quick", action="store_true")
    ap.add_argument("--out", default="modis_t_table.svg")
    a = ap.parse_args()
    base = tomllib.loads(SCENARIO.read_text())
    if a.quick:
        base["dt"] = 0.01
    rows = {}
    for modes in ("rigid", "rigid+22", "all"):
        sc = dict(base, mmc=dict(base["mmc"], predictor_modes=modes))
        r = mmcsim.run_scenario(sc, base_dir=SCENARIO.parent, history_every=50, progress=True)
        axis = r.jitter["axes"][0]  # ceres_los_roll
        rows["uncompensated"] = [w["peak_to_peak"] for w in axis["uncompensated"]]
        rows[modes] = [w["peak_to_peak"] for w in axis["compensated"]]
    windows = [w["window_s"] for w in axis["uncompensated"]]
    print(f"{axis['output']}, arcsec (ours / report)")
    print(f"{'row':<15}" + "".join(f"{f'{w:g} s':>18}" for w in windows))
    for name in REPORT:
        cells = "".join(f"{f'{o:.4f} / {p:g}':>18}" for o, p in zip(rows[name], REPORT[name]))
        print(f"{name:<15}{cells}")
    try:
        import matplotlib

        matplotlib.use("Agg")
        import matplotlib.pyplot as plt
    except ImportError:
        print("(matplotlib is not installed: no plot)")
        return
    fig, ax = plt.subplots(figsize=(7, 4))
    for i, name in enumerate(REPORT):
        line = ax.loglog(windows, rows[name], "o-", label=f"{name} (mmcsim)")[0]
        ax.loglog(windows, REPORT[name], "x--", color=line.get_color(), label=f"{name} (report)")
    ax.set_xlabel("window, s")
    ax.set_ylabel("peak-to-peak jitter, arcsec")
    ax.set_title("MODIS-T: CERES roll line of sight")
    ax.legend(fontsize=7, ncol=2)
    fig.tight_layout()
    fig.savefig(a.out)
    print(f"wrote {a.out}")


if __name__ == "__main__":
    main()
