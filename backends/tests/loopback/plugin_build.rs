//! Building the example plugin for the tests that load it (the backends' tests and the
//! end-to-end search test).

/// Builds the example plugin (in its own target directory: the one running these tests is
/// locked by cargo) and returns the library's path.
pub fn build_example_plugin() -> std::path::PathBuf {
    let root = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("..");
    let target = root.join("target/plugin-example");
    let status = std::process::Command::new(env!("CARGO"))
        .args([
            "build",
            "-q",
            "-p",
            "motiondisco-plugin-example",
            "--target-dir",
        ])
        .arg(&target)
        .current_dir(&root)
        .status()
        .unwrap();
    assert!(status.success());
    let lib = target.join(format!(
        "debug/{}motiondisco_plugin_example{}",
        std::env::consts::DLL_PREFIX,
        std::env::consts::DLL_SUFFIX
    ));
    assert!(lib.exists(), "{}", lib.display());
    lib
}
