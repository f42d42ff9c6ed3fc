//! Damaged and hostile URDFs are named errors, never a crash or a silently wrong chain:
//! nesting and size bounded before the XML parser sees the text, duplicate names, NaN or
//! reversed limits, non-finite axes; a huge but finite axis keeps its direction.

use capl_kinematics::{KinematicsError, SerialChain, URDF_DEPTH_LIMIT, URDF_SIZE_LIMIT};

fn robot(joints: &str) -> String {
    format!(
        r#"<?xml version="1.0"?>
<!-- a two-joint arm -->
<robot name="r">
  <link name="base"/><link name="l1"/><link name="tip"/>
  {joints}
</robot>"#
    )
}

fn joint(name: &str, parent: &str, child: &str, axis: &str, limit: &str) -> String {
    format!(
        r#"<joint name="{name}" type="revolute"><parent link="{parent}"/><child link="{child}"/>
    <origin xyz="0 0 0.1" rpy="0 0 0"/><axis xyz="{axis}"/><limit {limit} velocity="1" effort="1"/></joint>"#
    )
}

const LIMIT: &str = r#"lower="-1" upper="1""#;

fn good() -> String {
    robot(&(joint("j1", "base", "l1", "0 0 1", LIMIT) + &joint("j2", "l1", "tip", "0 1 0", LIMIT)))
}

#[test]
fn a_good_urdf_loads() {
    let c = SerialChain::from_urdf_str(&good(), "base", "tip").unwrap();
    assert_eq!(c.dof(), 2);
}

#[test]
fn deep_nesting_is_refused_before_parsing() {
    for levels in [URDF_DEPTH_LIMIT + 1, 20_000, 1_000_000] {
        let text = format!(
            "<robot name=\"r\">{}{}</robot>",
            "<a>".repeat(levels),
            "</a>".repeat(levels)
        );
        let e = SerialChain::from_urdf_str(&text, "base", "tip").unwrap_err();
        assert!(e.to_string().contains("nested deeper"), "{levels}: {e}");
    }
    // Self-closing elements, comments and declarations do not count as nesting.
    let flat = format!(
        "<?xml version=\"1.0\"?><!-- {} --><robot name=\"r\"><link name=\"x\"/></robot>",
        "<a>".repeat(2 * URDF_DEPTH_LIMIT)
    );
    let e = SerialChain::from_urdf_str(&flat, "x", "x").unwrap_err();
    assert!(!e.to_string().contains("nested deeper"), "{e}");
}

#[test]
fn oversized_files_are_refused_before_parsing() {
    let dir = std::env::temp_dir().join(format!("capl-urdf-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let big = dir.join("big.urdf");
    let mut text = good();
    text.push_str(&" ".repeat(URDF_SIZE_LIMIT));
    std::fs::write(&big, &text).unwrap();
    let e = SerialChain::from_urdf_file(&big, "base", "tip").unwrap_err();
    assert!(
        e.to_string().contains("big.urdf") && e.to_string().contains("MiB"),
        "{e}"
    );
    let e = SerialChain::from_urdf_file(&dir, "base", "tip").unwrap_err();
    assert!(matches!(e, KinematicsError::UrdfFile { .. }), "{e}");
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn duplicate_names_are_refused() {
    let joints =
        joint("j1", "base", "l1", "0 0 1", LIMIT) + &joint("j1", "l1", "tip", "0 1 0", LIMIT);
    let e = SerialChain::from_urdf_str(&robot(&joints), "base", "tip").unwrap_err();
    assert!(
        matches!(&e, KinematicsError::DuplicateName { kind: "joint", name, .. } if name == "j1"),
        "{e}"
    );
    let links = good().replace(
        r#"<link name="tip"/>"#,
        r#"<link name="tip"/><link name="l1"/>"#,
    );
    let e = SerialChain::from_urdf_str(&links, "base", "tip").unwrap_err();
    assert!(
        matches!(&e, KinematicsError::DuplicateName { kind: "link", .. }),
        "{e}"
    );
}

#[test]
fn bad_limits_and_axes_are_named() {
    for limit in [
        r#"lower="1" upper="-1""#,
        r#"lower="NaN" upper="1""#,
        r#"lower="-inf" upper="1""#,
    ] {
        let joints =
            joint("j1", "base", "l1", "0 0 1", limit) + &joint("j2", "l1", "tip", "0 1 0", LIMIT);
        let e = SerialChain::from_urdf_str(&robot(&joints), "base", "tip").unwrap_err();
        assert!(
            matches!(&e, KinematicsError::BadLimits { joint, .. } if joint == "j1"),
            "{limit}: {e}"
        );
    }
    let joints =
        joint("j1", "base", "l1", "0 NaN 1", LIMIT) + &joint("j2", "l1", "tip", "0 1 0", LIMIT);
    let e = SerialChain::from_urdf_str(&robot(&joints), "base", "tip").unwrap_err();
    assert!(
        matches!(
            &e,
            KinematicsError::NonFiniteUrdf {
                field: "axis xyz",
                ..
            }
        ),
        "{e}"
    );
    // A huge finite axis is still a direction (y here).
    let joints =
        joint("j1", "base", "l1", "0 1e300 1", LIMIT) + &joint("j2", "l1", "tip", "0 1 0", LIMIT);
    let c = SerialChain::from_urdf_str(&robot(&joints), "base", "tip").unwrap();
    let axis = c.joints()[0].axis();
    assert!((axis.y - 1.0).abs() < 1e-12, "{axis:?}");
}
