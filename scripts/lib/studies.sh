# Study definitions shared by the benchmark scripts (sourced; ROOT must be the repository root).
# One MODIS-T truth Monte Carlo and one predictor-frequency sweep, so that every benchmark
# that quotes "the Monte Carlo" or "the sweep" runs the same study.

# mc_study FILE NAME CASES DURATION_S SEED SAMPLING: a truth Monte Carlo of MODIS-T, every
# flexible mode's frequency normal with sigma 5 %, windows 1 and 9 s.
mc_study() {
cat > "$1" <<TOML
name = "$2"
scenario = "$ROOT/scenarios/eos-a1/modis_t.toml"
duration = $4
windows = [1.0, 9.0]
[study.monte_carlo]
n = $3
seed = $5
sampling = "$6"
perturb = "truth"
[[study.monte_carlo.parameter]]
parameter = "frequency_factor"
modes = "flexible"
per_mode = true
distribution = "normal"
mean = 1.0
sigma = 0.05
TOML
}

# sweep_study FILE NAME DURATION_S WINDOWS: the predictor frequency of mode 22 swept over
# +-10 % in 64 points; an empty DURATION_S or WINDOWS leaves the scenario's own.
sweep_study() {
{
  echo "name = \"$2\""
  echo "scenario = \"$ROOT/scenarios/eos-a1/modis_t.toml\""
  if [ -n "$3" ]; then echo "duration = $3"; fi
  if [ -n "$4" ]; then echo "windows = $4"; fi
  cat <<TOML
[[study.sweep]]
parameter = "predictor_frequency_factor"
modes = "22"
start = 0.9
stop = 1.1
count = 64
TOML
} > "$1"
}
