//! `mmcsim bench` end to end: the JSON object, its consistency, bad arguments, and a peak
//! memory that does not grow with the run length.

use crate::common::mmcsim;

fn bench_json(args: &[&str]) -> serde_json::Value {
    let mut all = vec!["bench", "--json", "--threads", "1"];
    all.extend_from_slice(args);
    let o = mmcsim(&all);
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(o.status.success(), "{err}");
    let out = String::from_utf8(o.stdout).unwrap();
    assert_eq!(out.trim().lines().count(), 1, "one JSON line: {out}");
    serde_json::from_str(out.trim()).unwrap_or_else(|e| panic!("{e}: {out}"))
}

#[test]
fn json_has_every_field_and_the_numbers_agree() {
    let v = bench_json(&["--cases", "2", "--modes", "20", "--steps", "200"]);
    for k in [
        "backend",
        "precision",
        "adapter",
        "threads",
        "cases",
        "modes",
        "steps",
        "case_mode_steps_per_s",
        "limit_case_mode_steps_per_s",
        "peak_rss_bytes",
    ] {
        assert!(v.get(k).is_some(), "field `{k}` missing: {v}");
    }
    assert_eq!(v["backend"], "cpu-simd");
    assert_eq!(v["precision"], "f64");
    assert_eq!(v["threads"], 1);
    assert_eq!(v["cases"], 2);
    assert_eq!(v["modes"], 20);
    assert_eq!(v["steps"], 200);
    assert!(!v["adapter"].as_str().unwrap().is_empty());
    let rate = v["case_mode_steps_per_s"].as_f64().unwrap();
    let wall = v["wall_s"].as_f64().unwrap();
    assert!(rate > 0.0 && wall > 0.0);
    // The rate is the work over the wall time; both printed as f64, so only rounding differs.
    assert!((rate * wall / (2.0 * 20.0 * 200.0) - 1.0).abs() < 1e-9);
    if cfg!(target_os = "linux") {
        let limit = v["limit_case_mode_steps_per_s"].as_f64().unwrap();
        let share = v["share_of_limit"].as_f64().unwrap();
        assert!(limit > 0.0);
        assert!((share - rate / limit).abs() <= 1e-9 * share);
        // A measured rate above the arithmetic limit would mean a wrong peak or a wrong count.
        assert!(share < 1.0, "share {share}");
        let peak = &v["peak"];
        let fma = peak["fma_per_s"].as_f64().unwrap();
        assert!((limit * 21.0 / fma - 1.0).abs() < 1e-12);
        assert_eq!(peak["cores"], 1);
        // The measured limit: the probe on the same thread, its best run, / 21.
        let measured = v["measured_limit_case_mode_steps_per_s"].as_f64().unwrap();
        let probe = &v["probe"];
        assert_eq!(probe["threads"], 1);
        assert!(probe["isa"].as_str().unwrap().len() > 1);
        let runs: Vec<f64> = probe["fma_per_s_runs"]
            .as_array()
            .unwrap()
            .iter()
            .map(|x| x.as_f64().unwrap())
            .collect();
        assert_eq!(runs.len(), 6, "3 repetitions before the loop, 3 after");
        let best = runs.iter().copied().fold(0.0, f64::max);
        assert_eq!(probe["fma_per_s"].as_f64().unwrap(), best);
        assert!((measured * 21.0 / best - 1.0).abs() < 1e-12);
        let mshare = v["share_of_measured_limit"].as_f64().unwrap();
        assert!((mshare - rate / measured).abs() <= 1e-9 * mshare);
        assert!(v["share_of_measured_limit_per_cpu_s"].as_f64().unwrap() > 0.0);
        assert!(v["peak_rss_bytes"].as_u64().unwrap() > 0);
    }
}

#[test]
fn f32_and_reference_run_and_report_their_precision() {
    let v = bench_json(&[
        "--precision",
        "f32",
        "--cases",
        "2",
        "--modes",
        "20",
        "--steps",
        "200",
    ]);
    assert_eq!(v["precision"], "f32");
    let r = bench_json(&[
        "--backend",
        "reference",
        "--cases",
        "2",
        "--modes",
        "20",
        "--steps",
        "200",
    ]);
    assert_eq!(r["backend"], "cpu");
    if cfg!(target_os = "linux") {
        // Same cores, twice the lanes in f32.
        let (l32, l64) = (
            v["limit_case_mode_steps_per_s"].as_f64().unwrap(),
            r["limit_case_mode_steps_per_s"].as_f64().unwrap(),
        );
        assert!((l32 / l64 - 2.0).abs() < 0.05, "{l32} {l64}");
    }
}

#[test]
fn peak_memory_does_not_grow_with_the_run_length() {
    if !cfg!(target_os = "linux") {
        return;
    }
    // Holding the outputs would cost 64 cases x 5 rows x 8 bytes = 2.5 kB per step: 50 MB over
    // 20 000 steps, against 5 MB over 2 000. Streaming keeps both runs within a few MiB
    // (allocator and thread-pool noise).
    let rss = |steps: &str| {
        bench_json(&["--cases", "64", "--modes", "20", "--steps", steps])["peak_rss_bytes"]
            .as_u64()
            .unwrap() as f64
    };
    let (short, long) = (rss("2000"), rss("20000"));
    assert!(
        long - short < 8.0 * 1048576.0,
        "peak RSS {short} B for 2000 steps, {long} B for 20000"
    );
}

#[test]
fn bad_arguments_are_exit_2_errors() {
    for (args, needle) in [
        (&["bench", "--cases", "0"][..], "--cases"),
        (&["bench", "--modes", "0"][..], "--modes"),
        (&["bench", "--steps", "0"][..], "--steps"),
        (
            &["bench", "--backend", "reference", "--precision", "f32"][..],
            "--precision",
        ),
        (&["bench", "--cases", "many"][..], "--cases"),
    ] {
        let o = mmcsim(args);
        let err = String::from_utf8_lossy(&o.stderr);
        assert_eq!(o.status.code(), Some(2), "{args:?}: {err}");
        assert!(!err.contains("panicked"), "{err}");
        assert!(err.contains(needle), "{args:?}: {err}");
    }
}

#[test]
fn the_figures_do_not_depend_on_the_thread_count() {
    // The jitter check (bits: serde_json writes the shortest repr that round-trips) of the
    // same run on 1 and 2 threads, f64 and f32; the unit tests compare every jitter figure.
    let run = |threads: &str, precision: &str| {
        let o = mmcsim(&[
            "bench",
            "--json",
            "--threads",
            threads,
            "--precision",
            precision,
            "--cases",
            "6",
            "--modes",
            "40",
            "--steps",
            "1500",
        ]);
        assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
        let v: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
        assert_eq!(v["threads"].as_u64(), Some(threads.parse().unwrap()));
        // CPU time where the kernel reports it (null elsewhere): positive, at most the
        // threads' share of the wall time (20 % slack for accounting granularity), and the
        // rate per CPU-second consistent with it.
        if let (Some(cpu), Some(per_cpu)) =
            (v["cpu_s"].as_f64(), v["case_mode_steps_per_cpu_s"].as_f64())
        {
            let wall = v["wall_s"].as_f64().unwrap();
            let n: f64 = threads.parse().unwrap();
            assert!(
                cpu > 0.0 && cpu <= 1.2 * n * wall + 1e-3,
                "cpu {cpu} s, wall {wall} s"
            );
            assert!((per_cpu * cpu / (6.0 * 40.0 * 1500.0) - 1.0).abs() < 1e-9);
        }
        v["los_jitter_1s_max"].as_f64().unwrap().to_bits()
    };
    for precision in ["f64", "f32"] {
        assert_eq!(run("1", precision), run("2", precision), "{precision}");
    }
}
