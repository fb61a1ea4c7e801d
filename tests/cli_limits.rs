//! Command-line flags go through the ranges the config file has: a count that would allocate
//! gigabytes is refused with a message before anything is built.

use std::process::Command;

fn icaps(args: &[&str]) -> (bool, String) {
    let out = Command::new(env!("CARGO_BIN_EXE_icaps"))
        .args(args)
        .output()
        .expect("run icaps");
    (
        out.status.success(),
        String::from_utf8_lossy(&out.stderr).into_owned(),
    )
}

#[test]
fn particle_counts_outside_the_config_range_are_refused() {
    for (args, bad) in [
        (
            &["track", "--dataset", "nowhere", "--particles", "1000000"][..],
            "1000000",
        ),
        (
            &["track", "--dataset", "nowhere", "--particles", "0"][..],
            "0",
        ),
        (
            &[
                "stream",
                "--dataset",
                "nowhere",
                "--scene",
                "s",
                "--particles",
                "many",
            ][..],
            "many",
        ),
        (&["bench", "--particles", "50,20000"][..], "20000"),
    ] {
        let (ok, stderr) = icaps(args);
        assert!(!ok, "{args:?} was accepted");
        assert!(
            stderr.contains("a particle count from 1 to 10000")
                && stderr.contains(&format!("got `{bad}`")),
            "{args:?}: {stderr}"
        );
    }
}

#[test]
fn every_numeric_flag_is_held_to_its_range() {
    let track = |flag: &str, value: &str| -> Vec<String> {
        ["track", "--dataset", "nowhere", flag, value]
            .map(String::from)
            .to_vec()
    };
    for (args, range) in [
        (track("--threads", "100"), "from 1 to 2"),
        (track("--threads", "0"), "from 1 to 2"),
        (track("--grid-level", "9"), "from 0 to 6"),
        (track("--refine-every", "4000000000"), "from 0 to 10000"),
        (track("--max-frames", "0"), "from 1 to"),
        (track("--viz-every", "0"), "from 1 to 1000000"),
        (track("--rate-hz", "nan"), "from 0.1 to 1000"),
        (track("--depth-unit-mm", "1e30"), "from 0.001 to 1000"),
        (track("--synthetic-frames", "0"), "from 1 to 10000000"),
        (
            ["codebook", "--category", "mug", "--grid-level", "7"]
                .map(String::from)
                .to_vec(),
            "from 0 to 6",
        ),
    ] {
        let args: Vec<&str> = args.iter().map(String::as_str).collect();
        let (ok, stderr) = icaps(&args);
        assert!(!ok, "{args:?} was accepted");
        assert!(
            stderr.contains("invalid value") && stderr.contains(range),
            "{args:?}: {stderr}"
        );
    }
}
