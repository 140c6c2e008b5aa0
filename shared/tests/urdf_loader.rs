//! URDF loader: `models/iiwa14.urdf` gives exactly the built-in model, fixed joints fold in, and
//! every failure case of the loader returns its typed error on a small URDF string.

use lbrgrasp_shared::dynamics::{flange_pose, gravity, mass_matrix};
use lbrgrasp_shared::urdf::{load_file, load_str, UrdfError, DEFAULT_BASE_LINK, DEFAULT_TIP_LINK};
use lbrgrasp_shared::{JointVector, Model};
use nalgebra::{Matrix3, Vector3};

const IIWA: &str = include_str!("../../models/iiwa14.urdf");

fn load(text: &str) -> Result<Model, UrdfError> {
    load_str(text, DEFAULT_BASE_LINK, DEFAULT_TIP_LINK)
}

fn max_diff(a: &[f64], b: &[f64]) -> f64 {
    a.iter().zip(b).fold(0.0, |m, (x, y)| m.max((x - y).abs()))
}

/// Every number of two models agrees to `tol`.
fn assert_models_equal(a: &Model, b: &Model, tol: f64) {
    for (i, (ja, jb)) in a.joints.iter().zip(&b.joints).enumerate() {
        let d = max_diff(
            &[ja.lower, ja.upper, ja.velocity, ja.effort, ja.acceleration],
            &[jb.lower, jb.upper, jb.velocity, jb.effort, jb.acceleration],
        );
        assert!(d < tol, "joint {i} limits differ by {d}");
        assert!((ja.axis - jb.axis).norm() < tol, "joint {i} axis");
        assert!(
            (ja.origin.to_homogeneous() - jb.origin.to_homogeneous()).norm() < tol,
            "joint {i} origin"
        );
    }
    for (i, (la, lb)) in a.links.iter().zip(&b.links).enumerate() {
        assert!((la.mass - lb.mass).abs() < tol, "link {i} mass");
        assert!((la.com - lb.com).norm() < tol, "link {i} com");
        assert!((la.inertia - lb.inertia).norm() < tol, "link {i} inertia");
    }
    assert!((a.flange.to_homogeneous() - b.flange.to_homogeneous()).norm() < tol);
    assert!((a.gravity - b.gravity).norm() < tol);
}

#[test]
fn models_file_is_the_builtin_model() {
    let path = concat!(env!("CARGO_MANIFEST_DIR"), "/../models/iiwa14.urdf");
    let m = load_file(path, DEFAULT_BASE_LINK, DEFAULT_TIP_LINK).unwrap();
    assert_models_equal(&m, &Model::iiwa14(), 1e-15);
}

#[test]
fn fixed_joints_fold_into_origins_and_inertials() {
    // Split A4's origin with a fixed joint (z 0.192 = 0.1 + 0.092) through a massless link.
    let split = IIWA
        .replace(
            r#"<parent link="lbr_link_3"/>
    <child link="lbr_link_4"/>
    <origin xyz="0 0.0105 0.192" rpy="0 0 0"/>"#,
            r#"<parent link="lbr_mid"/>
    <child link="lbr_link_4"/>
    <origin xyz="0 0.0105 0.092" rpy="0 0 0"/>"#,
        )
        .replace(
            "<link name=\"lbr_link_4\">",
            r#"<link name="lbr_mid"/>
  <joint name="mid" type="fixed"><parent link="lbr_link_3"/><child link="lbr_mid"/>
    <origin xyz="0 0 0.1" rpy="0 0 0"/></joint>
  <link name="lbr_link_4">"#,
        );
    assert_ne!(split, IIWA);
    let m = load(&split).unwrap();
    let q = JointVector::from_row_slice(&[0.3, -0.5, 0.7, 1.0, -0.4, 0.8, -0.2]);
    let b = Model::iiwa14();
    assert!((mass_matrix(&m, &q) - mass_matrix(&b, &q)).norm() < 1e-12);
    assert!((gravity(&m, &q) - gravity(&b, &q)).norm() < 1e-12);
    assert!(
        (flange_pose(&m, &q).to_homogeneous() - flange_pose(&b, &q).to_homogeneous()).norm()
            < 1e-12
    );

    // A mass on the flange link (rotated inertial origin) is the built-in model with a payload.
    let loaded = IIWA.replace(
        "<link name=\"lbr_link_ee\"/>",
        r#"<link name="lbr_link_ee"><inertial><origin xyz="0.01 0.02 0.1" rpy="0 0 1.5707963267948966"/>
      <mass value="2"/><inertia ixx="0.01" ixy="0" ixz="0" iyy="0.02" iyz="0" izz="0.025"/></inertial></link>"#,
    );
    let m = load(&loaded).unwrap();
    // Rotating by 90° about z swaps ixx and iyy.
    let p = b.with_payload(
        2.0,
        Vector3::new(0.01, 0.02, 0.1),
        Matrix3::from_diagonal(&Vector3::new(0.02, 0.01, 0.025)),
    );
    assert_models_equal(&m, &p, 1e-12);
}

/// A small 7-revolute chain `l0 … l7` (+ fixed `tip`) with unit-ish links; `edit` changes the
/// text of joint `k` (0-based) or link `k` (1-based) via the closures.
fn chain(joint: impl Fn(usize) -> String, link: impl Fn(usize) -> String) -> String {
    let mut s = String::from("<robot name=\"t\">\n<link name=\"l0\"/>\n");
    for k in 0..7 {
        s += &joint(k);
        s += &link(k + 1);
    }
    s += "<link name=\"tip\"/><joint name=\"ee\" type=\"fixed\"><parent link=\"l7\"/>\
          <child link=\"tip\"/><origin xyz=\"0 0 0.1\"/></joint></robot>";
    s
}

fn good_joint(k: usize) -> String {
    revolute(
        k,
        "0 0 1",
        r#"<limit lower="-1" upper="1" velocity="1" effort="10"/>"#,
    )
}

fn revolute(k: usize, axis: &str, limit: &str) -> String {
    format!(
        "<joint name=\"j{}\" type=\"revolute\"><parent link=\"l{k}\"/><child link=\"l{}\"/>\
         <origin xyz=\"0 0 0.2\" rpy=\"0 0 0\"/><axis xyz=\"{axis}\"/>{limit}</joint>\n",
        k + 1,
        k + 1
    )
}

fn good_link(k: usize) -> String {
    link_with(
        k,
        r#"<mass value="1"/><inertia ixx="0.01" ixy="0" ixz="0" iyy="0.01" iyz="0" izz="0.01"/>"#,
    )
}

fn link_with(k: usize, inertial: &str) -> String {
    format!("<link name=\"l{k}\"><inertial><origin xyz=\"0 0 0.1\"/>{inertial}</inertial></link>\n")
}

/// The good chain with joint `at` replaced.
fn bad_joint(at: usize, text: &str) -> String {
    chain(
        |k| {
            if k == at {
                text.replace("{k}", &k.to_string())
                    .replace("{c}", &(k + 1).to_string())
            } else {
                good_joint(k)
            }
        },
        good_link,
    )
}

/// The good chain with link `at` replaced.
fn bad_link(at: usize, inertial: &str) -> String {
    chain(good_joint, |k| {
        if k == at {
            link_with(k, inertial)
        } else {
            good_link(k)
        }
    })
}

fn load_t(text: &str) -> Result<Model, UrdfError> {
    load_str(text, "l0", "tip")
}

#[test]
fn good_small_chain_loads() {
    let m = load_t(&chain(good_joint, good_link)).unwrap();
    assert_eq!(m.joints[3].effort, 10.0);
    assert_eq!(m.joints[3].acceleration, 5.0);
    assert!((flange_pose(&m, &JointVector::zeros()).translation.z - 1.5).abs() < 1e-12);
    // Acceleration from a URDF 1.2 limit is taken over; a non-unit axis is normalised.
    let text = bad_joint(
        2,
        &revolute(
            2,
            "0 0 2",
            r#"<limit lower="-1" upper="1" velocity="1" effort="10" acceleration="7"/>"#,
        ),
    )
    .replace("<robot name=\"t\">", "<robot name=\"t\" version=\"1.2\">");
    let m = load_t(&text).unwrap();
    assert_eq!(m.joints[2].acceleration, 7.0);
    assert_eq!(m.joints[2].axis, Vector3::z());
}

#[test]
fn error_does_not_parse() {
    assert!(matches!(
        load_t("<robot name=\"x\"><link name="),
        Err(UrdfError::Parse(_))
    ));
    assert!(matches!(load_t("not xml at all"), Err(UrdfError::Parse(_))));
}

#[test]
fn error_unknown_base_or_tip_link() {
    let s = chain(good_joint, good_link);
    assert!(matches!(load_str(&s, "nope", "tip"), Err(UrdfError::LinkNotFound(l)) if l == "nope"));
    assert!(matches!(
        load_str(&s, "l0", "nope"),
        Err(UrdfError::LinkNotFound(_))
    ));
}

#[test]
fn error_not_a_serial_chain_between_base_and_tip() {
    let s = chain(good_joint, good_link);
    // Reversed: the base is below the tip.
    assert!(matches!(
        load_str(&s, "tip", "l0"),
        Err(UrdfError::NotSerialChain(_))
    ));
    // A link with two parents.
    let two = s.replace(
        "</robot>",
        "<joint name=\"x\" type=\"fixed\"><parent link=\"l0\"/><child link=\"l5\"/></joint></robot>",
    );
    assert!(matches!(load_t(&two), Err(UrdfError::NotSerialChain(_))));
}

#[test]
fn error_wrong_number_of_revolute_joints() {
    let s = chain(good_joint, good_link);
    // Ending at l6 leaves 6 revolute joints.
    assert!(matches!(
        load_str(&s, "l0", "l6"),
        Err(UrdfError::JointCount { found: 6 })
    ));
    // A fixed joint replacing one revolute also leaves 6.
    let fixed = bad_joint(
        4,
        "<joint name=\"j\" type=\"fixed\"><parent link=\"l{k}\"/><child link=\"l{c}\"/></joint>",
    );
    assert!(matches!(
        load_t(&fixed),
        Err(UrdfError::JointCount { found: 6 })
    ));
}

#[test]
fn error_unsupported_joint_type() {
    for kind in ["prismatic", "continuous", "floating"] {
        let s = bad_joint(
            1,
            &format!(
                "<joint name=\"p\" type=\"{kind}\"><parent link=\"l{{k}}\"/><child link=\"l{{c}}\"/>\
                 <axis xyz=\"0 0 1\"/><limit lower=\"-1\" upper=\"1\" velocity=\"1\" effort=\"1\"/></joint>"
            ),
        );
        match load_t(&s) {
            Err(UrdfError::UnsupportedJoint { joint, kind: k }) => {
                assert_eq!(joint, "p");
                assert_eq!(k, kind);
            }
            other => panic!("{kind}: {other:?}"),
        }
    }
}

#[test]
fn error_missing_inertial() {
    let s = chain(good_joint, |k| {
        if k == 3 {
            "<link name=\"l3\"/>".to_string()
        } else {
            good_link(k)
        }
    });
    assert!(matches!(load_t(&s), Err(UrdfError::MissingInertial(l)) if l == "l3"));
}

#[test]
fn error_non_positive_mass() {
    let s = bad_link(
        2,
        r#"<mass value="-1"/><inertia ixx="0.01" ixy="0" ixz="0" iyy="0.01" iyz="0" izz="0.01"/>"#,
    );
    assert!(matches!(load_t(&s), Err(UrdfError::NonPositiveMass { mass, .. }) if mass == -1.0));
    let s = bad_link(
        2,
        r#"<mass value="0"/><inertia ixx="0.01" ixy="0" ixz="0" iyy="0.01" iyz="0" izz="0.01"/>"#,
    );
    assert!(matches!(load_t(&s), Err(UrdfError::NonPositiveMass { .. })));
}

#[test]
fn error_inertia_not_positive_definite() {
    // Negative moment, and a singular one (large product of inertia).
    for t in [
        r#"<inertia ixx="-0.01" ixy="0" ixz="0" iyy="0.01" iyz="0" izz="0.01"/>"#,
        r#"<inertia ixx="0.01" ixy="0.01" ixz="0" iyy="0.01" iyz="0" izz="0.01"/>"#,
        // Finite but overflowing inside any eigen-solver: an error, not a hang.
        r#"<inertia ixx="1e300" ixy="1e300" ixz="-1e300" iyy="1e300" iyz="1e300" izz="1e300"/>"#,
    ] {
        let s = bad_link(5, &format!("<mass value=\"1\"/>{t}"));
        assert!(
            matches!(load_t(&s), Err(UrdfError::InertiaNotPositiveDefinite(l)) if l == "l5"),
            "{t}"
        );
    }
}

#[test]
fn error_triangle_inequality() {
    let s = bad_link(
        4,
        r#"<mass value="1"/><inertia ixx="0.01" ixy="0" ixz="0" iyy="0.01" iyz="0" izz="0.05"/>"#,
    );
    assert!(matches!(load_t(&s), Err(UrdfError::TriangleInequality(l)) if l == "l4"));
}

#[test]
fn error_nan_or_inf() {
    let s = bad_link(
        1,
        r#"<mass value="1"/><inertia ixx="NaN" ixy="0" ixz="0" iyy="0.01" iyz="0" izz="0.01"/>"#,
    );
    assert!(matches!(load_t(&s), Err(UrdfError::NonFinite(_))));
    let s = bad_link(
        1,
        r#"<mass value="inf"/><inertia ixx="0.01" ixy="0" ixz="0" iyy="0.01" iyz="0" izz="0.01"/>"#,
    );
    assert!(matches!(load_t(&s), Err(UrdfError::NonFinite(_))));
    let s = chain(good_joint, good_link).replace(
        "<origin xyz=\"0 0 0.2\" rpy=\"0 0 0\"/>",
        "<origin xyz=\"0 NaN 0.2\"/>",
    );
    assert!(matches!(load_t(&s), Err(UrdfError::NonFinite(w)) if w.contains("origin of joint")));
    let s = bad_joint(
        0,
        &revolute(
            0,
            "0 0 1",
            r#"<limit lower="NaN" upper="1" velocity="1" effort="10"/>"#,
        ),
    );
    assert!(matches!(load_t(&s), Err(UrdfError::NonFinite(_))));
    let s = bad_joint(
        0,
        &revolute(
            0,
            "0 inf 1",
            r#"<limit lower="-1" upper="1" velocity="1" effort="10"/>"#,
        ),
    );
    assert!(matches!(load_t(&s), Err(UrdfError::NonFinite(_))));
}

#[test]
fn error_missing_limits() {
    for limit in [
        "",
        r#"<limit lower="1" upper="-1" velocity="1" effort="10"/>"#,
        r#"<limit lower="-1" upper="1" velocity="1"/>"#,
        r#"<limit lower="-1" upper="1" velocity="0" effort="10"/>"#,
    ] {
        let s = bad_joint(6, &revolute(6, "0 1 0", limit));
        assert!(
            matches!(load_t(&s), Err(UrdfError::MissingLimits(j)) if j == "j7"),
            "{limit:?}"
        );
    }
}

#[test]
fn error_zero_axis() {
    let s = bad_joint(
        3,
        &revolute(
            3,
            "0 0 0",
            r#"<limit lower="-1" upper="1" velocity="1" effort="10"/>"#,
        ),
    );
    assert!(matches!(load_t(&s), Err(UrdfError::ZeroAxis(j)) if j == "j4"));
}

#[test]
fn error_unreadable_file() {
    let e = load_file("/nonexistent/dir/robot.urdf", "a", "b").unwrap_err();
    assert!(matches!(e, UrdfError::Io { .. }));
    assert!(e.to_string().contains("/nonexistent/dir/robot.urdf"));
}

/// The Drake iiwa14 description (iiwa14-model.md §1b): rotated joint frames (rpy), all axes z,
/// diagonal inertials. Same kinematics as lbr-stack, different inertials. Note: for links 2 and 4
/// the table in §1b lists (ixx, izz, iyy) where the description behind the Pinocchio values has
/// (ixx, iyy, izz); the figures below are in URDF order, and with the doc's order the mass
/// matrix differs by exactly iyy − izz on those axes.
fn drake_urdf() -> String {
    use std::f64::consts::PI;
    let joints: [([f64; 3], [f64; 3]); 7] = [
        ([0.0, 0.0, 0.1575], [0.0, 0.0, 0.0]),
        ([0.0, 0.0, 0.2025], [PI / 2.0, 0.0, PI]),
        ([0.0, 0.2045, 0.0], [PI / 2.0, 0.0, PI]),
        ([0.0, 0.0, 0.2155], [PI / 2.0, 0.0, 0.0]),
        ([0.0, 0.1845, 0.0], [-PI / 2.0, PI, 0.0]),
        ([0.0, 0.0, 0.2155], [PI / 2.0, 0.0, 0.0]),
        ([0.0, 0.081, 0.0], [-PI / 2.0, PI, 0.0]),
    ];
    let links: [(f64, [f64; 3], [f64; 3]); 7] = [
        (5.76, [0.0, -0.03, 0.12], [0.033, 0.0333, 0.0123]),
        (6.35, [0.0003, 0.059, 0.042], [0.0305, 0.011, 0.0304]),
        (3.5, [0.0, 0.03, 0.13], [0.025, 0.0238, 0.0076]),
        (3.5, [0.0, 0.067, 0.034], [0.017, 0.006, 0.0164]),
        (3.5, [0.0001, 0.021, 0.076], [0.01, 0.0087, 0.00449]),
        (1.8, [0.0, 0.0006, 0.0004], [0.0049, 0.0047, 0.0036]),
        (1.2, [0.0, 0.0, 0.02], [0.001, 0.001, 0.001]),
    ];
    let v = |a: [f64; 3]| format!("{} {} {}", a[0], a[1], a[2]);
    let mut s = String::from(
        "<robot name=\"drake\"><link name=\"base\"><inertial><mass value=\"5\"/>\
         <inertia ixx=\"0.05\" ixy=\"0\" ixz=\"0\" iyy=\"0.06\" iyz=\"0\" izz=\"0.03\"/></inertial></link>\n",
    );
    for (k, ((xyz, rpy), (mass, com, d))) in joints.iter().zip(links.iter()).enumerate() {
        let parent = if k == 0 {
            "base".to_string()
        } else {
            format!("l{k}")
        };
        s += &format!(
            "<joint name=\"j{}\" type=\"revolute\"><parent link=\"{parent}\"/><child link=\"l{}\"/>\
             <origin xyz=\"{}\" rpy=\"{}\"/><axis xyz=\"0 0 1\"/>\
             <limit lower=\"-2\" upper=\"2\" velocity=\"1\" effort=\"40\"/></joint>\n",
            k + 1,
            k + 1,
            v(*xyz),
            v(*rpy)
        );
        s += &format!(
            "<link name=\"l{}\"><inertial><origin xyz=\"{}\"/><mass value=\"{mass}\"/>\
             <inertia ixx=\"{}\" ixy=\"0\" ixz=\"0\" iyy=\"{}\" iyz=\"0\" izz=\"{}\"/></inertial></link>\n",
            k + 1,
            v(*com),
            d[0],
            d[1],
            d[2]
        );
    }
    s += "<link name=\"ee\"/><joint name=\"ee\" type=\"fixed\"><parent link=\"l7\"/>\
          <child link=\"ee\"/><origin xyz=\"0 0 0.045\" rpy=\"3.141592653589793 3.141592653589793 3.141592653589793\"/></joint></robot>";
    s
}

#[test]
fn rotated_joint_frames_match_pinocchio_on_the_drake_model() {
    use lbrgrasp_shared::dynamics::rnea;
    let m = load_str(&drake_urdf(), "base", "ee").unwrap();
    let q = JointVector::from_row_slice(&[0.3, -0.5, 0.7, 1.0, -0.4, 0.8, -0.2]);
    // Same kinematics as lbr-stack (iiwa14-model.md §1b "How the models differ").
    let a = flange_pose(&m, &q).to_homogeneous();
    let b = flange_pose(&Model::iiwa14(), &q).to_homogeneous();
    assert!((a - b).norm() < 1e-12, "{a} vs {b}");
    // Pinocchio 4.1.0 on the Drake description (pinocchio-reference-values.json, "drake").
    let g = [
        5.329070518200751e-15,
        46.07130123509881,
        6.527608286024404,
        -22.255069223401485,
        0.7705576544279732,
        0.6789671432981065,
        0.0,
    ];
    assert!(
        max_diff(gravity(&m, &q).as_slice(), &g) < 1e-9,
        "{}",
        gravity(&m, &q)
    );
    let v = JointVector::from_row_slice(&[0.1, -0.2, 0.3, -0.4, 0.5, -0.6, 0.7]);
    let acc = JointVector::from_row_slice(&[0.5, -0.4, 0.3, -0.2, 0.1, 0.0, -0.1]);
    let tau = [
        0.8250332238574514,
        45.1968795883084,
        6.736612377881631,
        -21.79367877178041,
        0.7473713602880299,
        0.6529433104237696,
        0.001123074556341686,
    ];
    assert!(max_diff(rnea(&m, &q, &v, &acc).as_slice(), &tau) < 1e-9);
    let mm = mass_matrix(&m, &q);
    let row0 = [
        2.1447519219458044,
        0.6054360250902251,
        0.9449129051130833,
        0.4288537750292514,
        -0.051104946877864973,
        -0.005879352814961552,
        0.0008204831569554918,
    ];
    let diag = [
        2.1447519219458044,
        3.9556662954249955,
        0.5901977261107374,
        0.8429818476844166,
        0.018136395009072624,
        0.016841848,
        0.001,
    ];
    let got_row0: Vec<f64> = mm.row(0).iter().copied().collect();
    assert!(max_diff(&got_row0, &row0) < 1e-9);
    assert!(max_diff(mm.diagonal().as_slice(), &diag) < 1e-9);
}
