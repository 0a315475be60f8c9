//! Runs the Python cross-checks in tests/python (third-party readers and reference
//! implementations: pycocotools, OpenEXR, OpenCV, scipy, ...) against this build's binary.
//!
//! Where the Python packages of tests/python/requirements.txt are missing, the test is skipped
//! with a message, except under CI (`CI` set), where that is a failure: `.ci/run` installs them.

use std::process::Command;

#[test]
fn python_cross_checks_pass() {
    let dir = concat!(env!("CARGO_MANIFEST_DIR"), "/tests/python");
    let probe = Command::new("python3")
        .args(["-c", "import pytest, numpy"])
        .output();
    let available = probe.as_ref().is_ok_and(|o| o.status.success());
    if !available {
        let message = "python3 with pytest and numpy is missing (pip install -r tests/python/requirements.txt)";
        assert!(std::env::var_os("CI").is_none(), "{message}");
        eprintln!("skipping the Python cross-checks: {message}");
        return;
    }
    let output = Command::new("python3")
        .args(["-m", "pytest", "-q", "-p", "no:cacheprovider", dir])
        .env("SYNTH_BIN", env!("CARGO_BIN_EXE_synth"))
        .env("NODEVICE_SELECT", "1")
        .output()
        .expect("run pytest");
    let stdout = String::from_utf8_lossy(&output.stdout);
    let stderr = String::from_utf8_lossy(&output.stderr);
    // Exit code 5: no tests collected, which counts as a failure here as well.
    assert!(
        output.status.success(),
        "Python cross-checks failed ({:?}):\n{stdout}\n{stderr}",
        output.status.code()
    );
    eprintln!("{}", stdout.lines().last().unwrap_or_default());
}
