//! Every unsupported or non-physical URDF element is refused with an error naming it.

use wqm_models::{Model, ModelError};

const INERTIAL: &str = r#"<inertial><mass value="1"/><inertia ixx="0.01" ixy="0" ixz="0" iyy="0.01" iyz="0" izz="0.01"/></inertial>"#;

fn link(name: &str) -> String {
    format!(r#"<link name="{name}">{INERTIAL}</link>"#)
}

fn joint(name: &str, kind: &str, parent: &str, child: &str) -> String {
    format!(
        r#"<joint name="{name}" type="{kind}"><parent link="{parent}"/><child link="{child}"/><axis xyz="0 0 1"/><limit lower="-1" upper="1" effort="1" velocity="1"/></joint>"#
    )
}

fn robot(body: &str) -> String {
    format!(r#"<?xml version="1.0"?><robot name="t">{body}</robot>"#)
}

fn load(body: &str) -> Result<Model, ModelError> {
    Model::from_urdf_str(&robot(body))
}

#[test]
fn planar_and_floating_joints_inside_the_tree_are_refused_by_name() {
    for kind in ["planar", "floating"] {
        let err = load(&format!("{}{}{}", link("a"), link("b"), joint("j_bad", kind, "a", "b"))).unwrap_err();
        assert!(matches!(&err, ModelError::UnsupportedJoint { joint, .. } if joint == "j_bad"), "{err}");
        assert!(err.to_string().contains(kind), "{err}");
    }
}

#[test]
fn a_link_with_two_parents_is_a_loop() {
    let body = format!(
        "{}{}{}{}{}",
        link("a"),
        link("b"),
        link("c"),
        joint("j1", "revolute", "a", "c"),
        joint("j2", "revolute", "b", "c")
    );
    let err = load(&body).unwrap_err();
    assert!(matches!(&err, ModelError::Loop { link, joints } if link == "c" && joints.len() == 2), "{err}");
}

#[test]
fn several_roots_are_refused_and_listed() {
    let err = load(&format!("{}{}", link("a"), link("b"))).unwrap_err();
    assert!(matches!(&err, ModelError::Roots { roots } if roots.len() == 2), "{err}");
}

#[test]
fn an_undefined_link_is_named() {
    let err = load(&format!("{}{}", link("a"), joint("j", "revolute", "a", "ghost"))).unwrap_err();
    assert!(matches!(&err, ModelError::UnknownLink { link, role: "child", .. } if link == "ghost"), "{err}");
}

#[test]
fn a_moving_joint_without_any_mass_below_it_names_the_missing_inertial() {
    let err = load(&format!(r#"{}<link name="empty"/>{}"#, link("a"), joint("j", "revolute", "a", "empty"))).unwrap_err();
    assert!(matches!(&err, ModelError::MissingInertia { joint, link } if joint == "j" && link == "empty"), "{err}");
    // A massless link is fine when the subtree it moves has mass.
    let ok = format!(
        r#"{}<link name="empty"/>{}{}{}"#,
        link("a"),
        joint("j", "revolute", "a", "empty"),
        link("heavy"),
        joint("j2", "revolute", "empty", "heavy")
    );
    assert!(load(&ok).is_ok());
}

#[test]
fn non_physical_inertias_are_refused_with_the_link_name() {
    let cases = [
        ("negative mass", r#"<mass value="-1"/><inertia ixx="0.01" ixy="0" ixz="0" iyy="0.01" iyz="0" izz="0.01"/>"#),
        ("triangle inequality", r#"<mass value="1"/><inertia ixx="0.01" ixy="0" ixz="0" iyy="0.01" iyz="0" izz="0.05"/>"#),
        ("negative moment", r#"<mass value="1"/><inertia ixx="0.01" ixy="0.02" ixz="0" iyy="0.01" iyz="0" izz="0.01"/>"#),
    ];
    for (what, inertial) in cases {
        let body = format!(r#"{}<link name="bad"><inertial>{inertial}</inertial></link>{}"#, link("a"), joint("j", "revolute", "a", "bad"));
        let err = load(&body).unwrap_err();
        assert!(matches!(&err, ModelError::NonPhysicalInertia { link, .. } if link == "bad"), "{what}: {err}");
    }
}

#[test]
fn a_zero_axis_and_inverted_limits_are_refused() {
    let zero_axis = format!(
        r#"{}{}<joint name="j" type="revolute"><parent link="a"/><child link="b"/><axis xyz="0 0 0"/><limit lower="-1" upper="1" effort="1" velocity="1"/></joint>"#,
        link("a"),
        link("b")
    );
    assert!(matches!(load(&zero_axis).unwrap_err(), ModelError::InvalidAxis { joint, .. } if joint == "j"));
    let inverted = format!(
        r#"{}{}<joint name="j" type="revolute"><parent link="a"/><child link="b"/><axis xyz="0 0 1"/><limit lower="1" upper="-1" effort="1" velocity="1"/></joint>"#,
        link("a"),
        link("b")
    );
    assert!(matches!(load(&inverted).unwrap_err(), ModelError::InvalidLimits { joint, .. } if joint == "j"));
}

#[test]
fn duplicate_names_and_malformed_xml_are_refused() {
    let err = load(&format!("{}{}", link("a"), link("a"))).unwrap_err();
    assert!(matches!(&err, ModelError::Duplicate { what: "link", name } if name == "a"), "{err}");
    assert!(matches!(Model::from_urdf_str("<robot name='x'><link name='a'>").unwrap_err(), ModelError::UrdfParse(_)));
}

#[test]
fn meshes_are_not_needed() {
    let body = format!(
        r#"<link name="a">{INERTIAL}<collision><geometry><mesh filename="package://nowhere/a.stl"/></geometry></collision></link>"#
    );
    let model = load(&body).unwrap();
    assert_eq!(model.collisions().len(), 1);
}

#[test]
fn unknown_joint_and_frame_names_list_the_valid_ones() {
    let model = load(&format!("{}{}{}", link("a"), link("b"), joint("elbow", "revolute", "a", "b"))).unwrap();
    let err = model.joint_id("elbw").unwrap_err().to_string();
    assert!(err.contains("elbw") && err.contains("elbow"), "{err}");
    let err = model.frame_id("c").unwrap_err().to_string();
    assert!(err.contains("a, b"), "{err}");
}

#[test]
fn wrong_lengths_of_q_and_v_report_the_expected_layout() {
    let model = load(&format!("{}{}{}", link("a"), link("b"), joint("elbow", "revolute", "a", "b"))).unwrap();
    let mut data = wqm_models::Data::new(&model);
    let q = nalgebra::DVector::zeros(5);
    let err = wqm_models::crba(&model, &mut data, &q).unwrap_err().to_string();
    assert!(err.contains("expected 8") && err.contains("elbow"), "{err}");
    let err = model.check_configuration(&[0.0; 8]).unwrap_err().to_string();
    assert!(err.contains("unit norm"), "{err}");
}
