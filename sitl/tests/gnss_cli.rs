//! `driftguard-sitl gnss-solve` end to end on the shared RINEX files (`../shared/data/rinex`; skipped in one line where absent).
#![allow(clippy::unwrap_used, clippy::expect_used, clippy::panic)]

mod common;
use common::{Out, output, sitl};

/// The shared RINEX files (`../shared/data/rinex`; each test first checks they are there).
fn rinex() -> std::path::PathBuf {
    common::shared_data("rinex").unwrap_or_default()
}

/// `driftguard-sitl gnss-solve --obs OBS --nav NAV` on the shared RINEX files.
fn gnss_solve(obs: &str, nav: &str) -> Out {
    output(
        sitl()
            .arg("gnss-solve")
            .arg("--obs")
            .arg(rinex().join(obs))
            .arg("--nav")
            .arg(rinex().join(nav)),
    )
}

#[test]
fn gnss_solve_writes_one_row_per_epoch() {
    if common::shared_data("rinex").is_none() {
        return;
    }
    let out = gnss_solve("30400920.05o", "30400920.05n");
    let mut lines = out.success().lines();
    assert_eq!(
        lines.next(),
        Some("epoch,x_m,y_m,z_m,clock_m,sats,iterations,gdop,chi2")
    );
    let rows: Vec<Vec<&str>> = lines.map(|l| l.split(',').collect()).collect();
    assert_eq!(rows.len(), 120);
    assert_eq!(rows[0][0], "2005-04-02T00:00:00.000");
    assert_eq!(rows[119][0], "2005-04-02T00:59:29.996");
    for r in &rows {
        assert_eq!(r.len(), 9);
        let x: f64 = r[1].parse().unwrap();
        assert!((x + 3_978_242.4).abs() < 10.0, "{r:?}");
        let sats: usize = r[5].parse().unwrap();
        assert!(sats >= 4);
    }
}

#[test]
fn gnss_solve_names_the_bad_file_and_line() {
    if common::shared_data("rinex").is_none() {
        return;
    }
    let out = gnss_solve("30400920.05n", "30400920.05n");
    assert!(!out.ok);
    let err = out.stderr;
    assert!(err.contains("--obs") && err.contains("line 1"), "{err}");
    assert_eq!(err.trim().lines().count(), 1, "{err}");
}

#[test]
fn gnss_solve_ends_with_the_summary_the_readme_quotes() {
    if common::shared_data("rinex").is_none() {
        return;
    }
    let out = gnss_solve("30400920.05o", "30400920.05n");
    assert!(out.ok, "{}", out.stderr);
    let last = out
        .stderr
        .trim()
        .lines()
        .last()
        .unwrap_or_default()
        .to_owned();
    let want = "gnss-solve: 120/120 epochs solved; 3-D error against the header position: median ";
    assert!(last.starts_with(want), "{last}");
    let num = |key: &str| -> f64 {
        let rest = &last[last.find(key).unwrap() + key.len()..];
        rest.split(' ').next().unwrap().parse().unwrap()
    };
    let (median, max) = (num("median "), num("max "));
    assert!(median <= 2.0 && max <= 6.0 && median <= max, "{last}");
}

#[test]
fn gnss_solve_summary_medians() {
    if common::shared_data("rinex").is_none() {
        return;
    }
    use driftguard_sitl::cli::gnss_solve::summary;
    assert_eq!(
        summary(3, 4, true, &mut [3.0, 1.0, 2.0]),
        "gnss-solve: 3/4 epochs solved; 3-D error against the header position: median 2.00 m, max 3.00 m"
    );
    assert!(summary(2, 2, true, &mut [1.0, 2.0]).contains("median 1.50 m"));
    assert!(summary(2, 2, false, &mut []).contains("no APPROX POSITION XYZ"));
}
