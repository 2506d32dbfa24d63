//! `sparklebake report --quick`: the three files, every knob, every stiff case finite and
//! within 4 standard errors of the identity.

#[path = "common/cli.rs"]
mod cli;
use cli::{bin, run_ok, scratch};

#[test]
fn quick_report_has_every_knob_and_finite_stiff_cases() {
    let dir = scratch("report");
    let stdout = run_ok(bin().args(["report", "--quick", "--out"]).arg(&dir));
    assert!(stdout.contains("non-finite values: 0"), "{stdout}");
    let csv = std::fs::read_to_string(dir.join("report.csv")).unwrap();
    let mut lines = csv.lines();
    assert_eq!(lines.next(), Some("knob,setting,seconds,error,error_kind,non_finite"));
    let rows: Vec<Vec<String>> = lines.map(|l| split_csv(l)).collect();
    for knob in [
        "table size",
        "bernoulli threshold",
        "normal table step",
        "finite-light tolerance",
        "central-limit threshold",
        "depth cut-off",
        "atlas resolution",
        "float",
        "stiff",
    ] {
        assert!(rows.iter().filter(|r| r[0] == knob).count() >= 2, "knob {knob} missing");
    }
    assert_eq!(rows.iter().filter(|r| r[0] == "stiff").count(), sparklebake::report::stiff_cases().len());
    for r in &rows {
        let (seconds, error, non_finite): (f64, f64, u64) =
            (r[2].parse().unwrap(), r[3].parse().unwrap(), r[5].parse().unwrap());
        assert!(seconds.is_finite() && seconds >= 0.0 && error.is_finite() && error >= 0.0, "{r:?}");
        assert_eq!(non_finite, 0, "{r:?}");
        if r[0] == "stiff" {
            assert!(error < 4.0, "stiff case {} misses the identity by {error} standard errors", r[1]);
        }
    }
    // The table error falls as the table grows, to zero for direct evaluation.
    let table: Vec<f64> = rows.iter().filter(|r| r[0] == "table size").map(|r| r[3].parse().unwrap()).collect();
    assert!(table.windows(2).all(|w| w[1] <= w[0]) && *table.last().unwrap() == 0.0, "{table:?}");
    // Eq. (4) errs by per cents on area lights and narrow spreads; every tolerance meets itself,
    // and the exact setting is the reference.
    let finite: Vec<(String, f64)> = rows
        .iter()
        .filter(|r| r[0] == "finite-light tolerance")
        .map(|r| (r[1].clone(), r[3].parse().unwrap()))
        .collect();
    for (setting, error) in &finite {
        match setting.parse::<f64>() {
            Ok(tolerance) => assert!(*error <= tolerance, "tolerance {tolerance}: error {error}"),
            Err(_) if setting == "exact" => assert_eq!(*error, 0.0),
            Err(_) => assert!(*error > 0.01, "eq. (4) errs by only {error} on lights up to 15 degrees"),
        }
    }
    // The table over normals on a ring, a core on a pedestal and index 0.7 keeps every sparkle
    // (an infinite error otherwise) and meets its stated error: (step / width)² / 2 for a
    // tabulated density, / 8 for the Gaussian.
    let step = sparklebake::sparkle::Settings::default().normal_table_step;
    let paints: Vec<(String, f64)> =
        rows.iter().filter(|r| r[0] == "normal table paints").map(|r| (r[1].clone(), r[3].parse().unwrap())).collect();
    assert_eq!(paints.len(), 3, "{paints:?}");
    for (paint, error) in &paints {
        let stated = step * step / if paint.starts_with("index") { 8.0 } else { 2.0 };
        assert!(*error <= stated, "normal table on {paint}: mean error {error} above the stated {stated}");
    }
    assert!(std::fs::read_to_string(dir.join("report.md")).unwrap().contains("## Stiff and extreme cases"));
    let png = std::fs::read(dir.join("report.png")).unwrap();
    assert_eq!(&png[1..4], b"PNG");
    std::fs::remove_dir_all(&dir).ok();
}

/// Splits one CSV line with quoted fields (no escaped quotes inside).
fn split_csv(line: &str) -> Vec<String> {
    let mut out = Vec::new();
    let mut cur = String::new();
    let mut quoted = false;
    for ch in line.chars() {
        match ch {
            '"' => quoted = !quoted,
            ',' if !quoted => out.push(std::mem::take(&mut cur)),
            c => cur.push(c),
        }
    }
    out.push(cur);
    out
}
