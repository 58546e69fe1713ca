//! Loader behaviour on other URDFs and bad input: every error names the file and the element.

use robots::{Shape, from_urdf_str};

const INERTIA: &str = r#"<inertial><mass value="1"/><inertia ixx="0.01" ixy="0" ixz="0" iyy="0.01" iyz="0" izz="0.01"/></inertial>"#;

fn arm(joint_type: &str, extra: &str) -> String {
    format!(
        r#"<robot name="arm">
  <link name="base">{INERTIA}</link>
  <link name="upper">{INERTIA}
    <collision name="rod"><origin xyz="0 0 0.1"/><geometry><cylinder radius="0.02" length="0.2"/></geometry></collision>
    <collision name="rod_cap0"><origin xyz="0 0 0"/><geometry><sphere radius="0.02"/></geometry></collision>
    <collision name="rod_cap1"><origin xyz="0 0 0.2"/><geometry><sphere radius="0.02"/></geometry></collision>
    <collision name="bar"><origin xyz="0.1 0 0" rpy="0 1.5707963267948966 0"/><geometry><cylinder radius="0.01" length="0.1"/></geometry></collision>
    <collision name="scan"><geometry><mesh filename="upper.stl"/></geometry></collision>
  </link>
  <joint name="j1" type="{joint_type}"><origin xyz="0 0 0.3"/><parent link="base"/><child link="upper"/><axis xyz="0 0 2"/><limit lower="-1" upper="1" effort="5" velocity="3"/></joint>
  {extra}
</robot>"#
    )
}

fn load_err(urdf: &str, side: Option<&str>) -> String {
    match from_urdf_str(urdf, "arm.urdf", side.map(|s| (s, "arm.toml"))) {
        Ok(_) => panic!("expected an error"),
        Err(e) => e.to_string(),
    }
}

#[test]
fn any_urdf_loads_with_its_joint_types_and_primitives() {
    let m = from_urdf_str(&arm("prismatic", ""), "arm.urdf", None).expect("loads");
    assert_eq!((m.nq, m.nv, m.njoints()), (8, 7, 1));
    assert_eq!(m.joint_kind[0], robots::model::JointKind::Prismatic);
    assert_eq!(
        m.joint_axis[0],
        robots::spatial::Vec3::z(),
        "axis normalised"
    );
    // The cylinder with a sphere on each end-cap centre is one capsule; the lone one stays a cylinder.
    let shapes: Vec<(&str, Shape)> = m
        .colliders
        .iter()
        .map(|c| (c.name.as_str(), c.shape))
        .collect();
    assert_eq!(
        shapes,
        [
            (
                "rod",
                Shape::Capsule {
                    half_length: 0.1,
                    radius: 0.02
                }
            ),
            (
                "bar",
                Shape::Cylinder {
                    half_length: 0.05,
                    radius: 0.01
                }
            )
        ]
    );
    assert_eq!(
        m.warnings,
        ["link `upper`: mesh collider `upper.stl` skipped (primitives only)"]
    );
    let c = from_urdf_str(&arm("continuous", ""), "arm.urdf", None).expect("loads");
    assert_eq!((c.lower[0], c.upper[0]), (f64::NEG_INFINITY, f64::INFINITY));
}

#[test]
fn structural_errors_name_the_element() {
    assert_eq!(
        load_err(&arm("floating", ""), None),
        "arm.urdf: joint `j1`: type Floating is not supported (revolute, continuous, prismatic or fixed)"
    );
    let orphan = arm("revolute", r#"<link name="loose"/>"#);
    assert_eq!(
        load_err(&orphan, None),
        "arm.urdf: expected one root link, found 2: base, loose"
    );
    let dangling = arm(
        "revolute",
        r#"<joint name="j2" type="fixed"><parent link="upper"/><child link="tool"/></joint>"#,
    );
    assert_eq!(
        load_err(&dangling, None),
        "arm.urdf: joint `j2`: child link `tool` is not declared"
    );
    let twice = arm(
        "revolute",
        r#"<link name="tool"/><joint name="j1" type="fixed"><parent link="upper"/><child link="tool"/></joint>"#,
    );
    assert_eq!(
        load_err(&twice, None),
        "arm.urdf: joint `j1` is declared twice"
    );
    let mimic = arm(
        "revolute",
        r#"<link name="tool"/><joint name="j2" type="revolute"><parent link="upper"/><child link="tool"/><mimic joint="j1"/><limit lower="-1" upper="1" effort="1" velocity="1"/></joint>"#,
    );
    assert_eq!(
        load_err(&mimic, None),
        "arm.urdf: joint `j2`: mimic joints are not supported"
    );
    assert!(
        load_err("<robot name='x'><link name='a'>", None)
            .starts_with("arm.urdf: not a readable URDF")
    );
}

#[test]
fn side_file_errors_name_the_field() {
    let urdf = arm("revolute", "");
    let contact =
        |body: &str| format!("[[contact]]\nname = \"tip\"\nchannel = \"left_ee\"\n{body}\n");
    let ok = "link = \"upper\"\norigin = [0, 0, 0.2]\nnormal = [0, 0, 1]\ntangent = [1, 0, 0]\nhalf_extents = [0.01, 0.01]";
    assert!(from_urdf_str(&urdf, "arm.urdf", Some((&contact(ok), "arm.toml"))).is_ok());
    assert_eq!(
        load_err(&urdf, Some(&contact(&ok.replace("upper", "wrist")))),
        "arm.toml: contact[0] `tip`: field `link`: no link `wrist` in the URDF"
    );
    assert_eq!(
        load_err(
            &urdf,
            Some(&contact(
                &ok.replace("tangent = [1, 0, 0]", "tangent = [1, 0, 1]")
            ))
        ),
        "arm.toml: contact[0] `tip`: field `tangent` must be orthogonal to `normal` (dot 7.071e-1)"
    );
    assert_eq!(
        load_err(
            &urdf,
            Some(&contact(&ok.replace("[0.01, 0.01]", "[0.01, 0]")))
        ),
        "arm.toml: contact[0] `tip`: field `half_extents` must be positive"
    );
    assert_eq!(
        load_err(&urdf, Some("[nominal]\njoint_pos = { j1 = 2.0 }")),
        "arm.toml: nominal.joint_pos.j1 = 2 is outside the limits [-1, 1]"
    );
    assert_eq!(
        load_err(&urdf, Some("[nominal]\njoint_pos = { elbow = 0.0 }")),
        "arm.toml: nominal.joint_pos: no joint `elbow` in the URDF"
    );
    assert_eq!(
        load_err(&urdf, Some("[collision]\nexclude = [[\"base\", \"hand\"]]")),
        "arm.toml: collision.exclude[0]: no link `hand` in the URDF"
    );
    let unknown = load_err(&urdf, Some("[nominal]\njoint_pos = {}\nheight = 1"));
    assert!(
        unknown.starts_with("arm.toml: TOML parse error at line 3")
            && unknown.contains("unknown field `height`"),
        "{unknown}"
    );
}

#[test]
fn from_path_reads_the_side_file_beside_the_urdf() {
    let dir = std::env::temp_dir().join(format!("robots-load-{}", std::process::id()));
    std::fs::create_dir_all(&dir).expect("temp dir");
    std::fs::write(dir.join("arm.urdf"), arm("revolute", "")).expect("write");
    std::fs::write(
        dir.join("arm.toml"),
        "urdf = \"arm.urdf\"\n[nominal]\njoint_pos = { j1 = 0.5 }\n",
    )
    .expect("write");
    let by_urdf = robots::from_path(&dir.join("arm.urdf")).expect("loads");
    let by_side = robots::from_path(&dir.join("arm.toml")).expect("loads");
    assert_eq!(
        (by_urdf.nominal.clone(), by_side.nominal.clone()),
        (vec![0.5], vec![0.5])
    );
    let missing = robots::from_path(&dir.join("none.urdf"))
        .expect_err("missing file")
        .to_string();
    assert!(missing.contains("none.urdf: cannot read"), "{missing}");
    std::fs::remove_dir_all(&dir).ok();
}
