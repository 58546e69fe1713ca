//! `motiondisco robot fk`.

use std::path::PathBuf;

use serde_json::Value;

use crate::motiondisco;

fn temp_file(name: &str, text: &str) -> PathBuf {
    let dir = std::env::temp_dir().join(format!("motiondisco-e2e-robot-{}", std::process::id()));
    std::fs::create_dir_all(&dir).expect("temp dir");
    let p = dir.join(name);
    std::fs::write(&p, text).expect("write");
    p
}

/// Runs `robot fk ... --json`, expecting success; the parsed report and stderr.
fn fk_json(args: &[&str]) -> (Value, String) {
    let mut all = vec!["robot", "fk"];
    all.extend_from_slice(args);
    all.push("--json");
    let out = motiondisco(&all);
    let stderr = String::from_utf8_lossy(&out.stderr).into_owned();
    assert_eq!(out.status.code(), Some(0), "{stderr}");
    (
        serde_json::from_slice(&out.stdout).expect("one JSON object"),
        stderr,
    )
}

fn vec3(v: &Value) -> [f64; 3] {
    let a = v.as_array().expect("array");
    [0, 1, 2].map(|i| a[i].as_f64().expect("number"))
}

#[test]
fn fk_json_gives_every_link_of_the_g1() {
    let q = temp_file(
        "stand.json",
        r#"{"base_pos": [0.5, 0, 0.7919], "base_quat_wxyz": [1, 0, 0, 0], "joint_pos": {}}"#,
    );
    let (v, stderr) = fk_json(&["--q", q.to_str().unwrap()]);
    let links = v["links"].as_object().expect("links");
    assert_eq!(links.len(), 39);
    assert_eq!(links.keys().next().map(String::as_str), Some("pelvis"));
    assert_eq!(vec3(&links["pelvis"]["pos"]), [0.5, 0.0, 0.7919]);
    // The zero pose puts the soles (0.035 below the ankle-roll frame) on the ground.
    let ankle = vec3(&links["left_ankle_roll_link"]["pos"]);
    assert!(
        (ankle[2] - 0.035).abs() < 1e-4 && (ankle[1] - 0.1185).abs() < 1e-4,
        "{ankle:?}"
    );
    assert!((v["mass"].as_f64().unwrap() - 33.341).abs() < 1e-3);
    assert!(
        stderr.contains("29 of 29 joints not given in joint_pos; they are at 0"),
        "{stderr}"
    );
}

#[test]
fn fk_follows_the_joint_angles() {
    // Elbow 0 holds the forearm level and forward; a negative angle folds it up, raising the hand.
    let flat = temp_file("flat.json", r#"{"joint_pos": {"left_elbow_joint": 0.0}}"#);
    let bent = temp_file("bent.json", r#"{"joint_pos": {"left_elbow_joint": -1.0}}"#);
    let z = |p: &PathBuf| {
        let (v, _) = fk_json(&["--q", p.to_str().unwrap()]);
        vec3(&v["links"]["left_wrist_yaw_link"]["pos"])[2]
    };
    assert!(
        z(&bent) > z(&flat) + 0.1,
        "elbow -1 rad raises the hand: {} vs {}",
        z(&bent),
        z(&flat)
    );
}

#[test]
fn fk_text_prints_a_table() {
    let q = temp_file("zero.json", "{}");
    let out = motiondisco(&["robot", "fk", "--q", q.to_str().unwrap()]);
    assert_eq!(out.status.code(), Some(0));
    let text = String::from_utf8_lossy(&out.stdout);
    assert!(text.lines().next().unwrap().starts_with("link"));
    assert_eq!(text.lines().count(), 40);
    assert!(text.lines().any(|l| l.starts_with("left_rubber_hand")));
}

#[test]
fn fk_bad_input_exits_2_naming_the_field() {
    let q = temp_file("bad.json", r#"{"joint_pos": {"left_elbow": 0.3}}"#);
    let out = motiondisco(&["robot", "fk", "--q", q.to_str().unwrap(), "--json"]);
    assert_eq!(out.status.code(), Some(2));
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(
        err.contains("bad.json: joint_pos: `left_elbow` is not a joint of g1_29dof"),
        "{err}"
    );
    assert!(out.stdout.is_empty());
    let missing = motiondisco(&["robot", "fk", "--q", "/nonexistent/q.json"]);
    assert_eq!(missing.status.code(), Some(2));
    let robot = temp_file(
        "broken.urdf",
        "<robot name='x'><link name='a'/><link name='b'/></robot>",
    );
    let out = motiondisco(&[
        "robot",
        "fk",
        "--q",
        q.to_str().unwrap(),
        "--robot",
        robot.to_str().unwrap(),
    ]);
    assert_eq!(out.status.code(), Some(2));
    assert!(
        String::from_utf8_lossy(&out.stderr)
            .contains("broken.urdf: expected one root link, found 2: a, b")
    );
}

#[test]
fn fk_loads_another_robot() {
    let urdf = temp_file(
        "pendulum.urdf",
        r#"<robot name="pendulum"><link name="base"/><link name="bob"/>
           <joint name="swing" type="revolute"><origin xyz="0 0 1"/><parent link="base"/><child link="bob"/>
           <axis xyz="0 1 0"/><limit lower="-3" upper="3" effort="1" velocity="1"/></joint></robot>"#,
    );
    let q = temp_file("swing.json", r#"{"joint_pos": {"swing": 0.5}}"#);
    let (v, _) = fk_json(&[
        "--q",
        q.to_str().unwrap(),
        "--robot",
        urdf.to_str().unwrap(),
    ]);
    let w = v["links"]["bob"]["quat_wxyz"]
        .as_array()
        .unwrap()
        .iter()
        .map(|x| x.as_f64().unwrap())
        .collect::<Vec<_>>();
    assert!(
        (w[0] - 0.25f64.cos()).abs() < 1e-12 && (w[2] - 0.25f64.sin()).abs() < 1e-12,
        "{w:?}"
    );
    assert_eq!(vec3(&v["links"]["bob"]["pos"]), [0.0, 0.0, 1.0]);
}
