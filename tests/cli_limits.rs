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
