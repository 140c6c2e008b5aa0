//! Golden values: FK from iiwa14-model.md §2, gravity / mass matrix / RNEA from the Pinocchio 4.1.0
//! reference values (pinocchio-reference-values.json, lbr-stack parameters) copied as figures.

use lbrgrasp_shared::dynamics::{flange_pose, gravity, mass_matrix, rnea};
use lbrgrasp_shared::{JointMatrix, JointVector, Model};

const Q_A: [f64; 7] = [0.3, -0.5, 0.7, 1.0, -0.4, 0.8, -0.2];
const Q_B: [f64; 7] = [1.0, 0.5, -0.5, -1.2, 0.3, -0.7, 1.5];

fn jv(a: [f64; 7]) -> JointVector {
    JointVector::from_row_slice(&a)
}

fn assert_close(got: &[f64], want: &[f64], tol: f64, what: &str) {
    assert_eq!(got.len(), want.len());
    for (i, (g, w)) in got.iter().zip(want).enumerate() {
        assert!(
            (g - w).abs() <= tol,
            "{what}[{i}]: got {g:.15e}, want {w:.15e}, diff {:.3e}",
            (g - w).abs()
        );
    }
}

#[test]
fn fk_zero_pose_is_straight_up() {
    let t = flange_pose(&Model::iiwa14(), &JointVector::zeros());
    assert_close(
        t.translation.vector.as_slice(),
        &[0.0, 0.0, 1.306],
        1e-12,
        "p",
    );
    let r = t.rotation.to_rotation_matrix();
    assert!((r.matrix() - nalgebra::Matrix3::identity()).norm() < 1e-12);
}

#[test]
fn fk_q_a_and_q_b() {
    let m = Model::iiwa14();
    let t = flange_pose(&m, &jv(Q_A));
    assert_close(
        t.translation.vector.as_slice(),
        &[-0.482971, -0.424034, 0.898208],
        1e-6,
        "p(q_a)",
    );
    let r = t.rotation.to_rotation_matrix();
    let want = [
        [0.706401, -0.633155, -0.316404],
        [0.459029, 0.750064, -0.476126],
        [0.538785, 0.191097, 0.820483],
    ];
    for (i, row) in want.iter().enumerate() {
        for (j, w) in row.iter().enumerate() {
            assert!((r[(i, j)] - w).abs() < 1e-6, "R(q_a)[{i}][{j}]");
        }
    }
    let t = flange_pose(&m, &jv(Q_B));
    assert_close(
        t.translation.vector.as_slice(),
        &[0.542488, 0.420335, 0.772546],
        1e-6,
        "p(q_b)",
    );
}

#[test]
fn gravity_matches_pinocchio() {
    let m = Model::iiwa14();
    let cases: [([f64; 7], [f64; 7]); 4] = [
        (
            [0.0; 7],
            [
                0.0,
                -0.007597695505410001,
                0.0,
                7.80869133e-06,
                0.0,
                -7.80869133e-06,
                0.0,
            ],
        ),
        (
            Q_A,
            [
                4.583000645652646e-15,
                39.58297042012302,
                5.071274692861807,
                -17.620742850176825,
                0.4646940799056945,
                0.22192159294630992,
                4.297023439641209e-06,
            ],
        ),
        (
            Q_B,
            [
                7.460698725481052e-16,
                -40.993335331006,
                -4.242260447254136,
                18.305339630150726,
                -0.4645041843180059,
                -0.3171133526346249,
                6.387787605421683e-06,
            ],
        ),
        (
            [0.0, core::f64::consts::FRAC_PI_2, 0.0, 0.0, 0.0, 0.0, 0.0],
            [
                4.930380657631324e-32,
                -69.7795635273507,
                -0.4491402012057606,
                18.947662184075938,
                -0.44980290741726026,
                -0.39209009172102,
                -5.205794219999999e-06,
            ],
        ),
    ];
    for (q, g) in cases {
        assert_close(gravity(&m, &jv(q)).as_slice(), &g, 1e-9, "g");
        // RNEA at rest is gravity.
        let z = JointVector::zeros();
        assert_close(rnea(&m, &jv(q), &z, &z).as_slice(), &g, 1e-9, "rnea(q,0,0)");
    }
}

const V: [f64; 7] = [0.1, -0.2, 0.3, -0.4, 0.5, -0.6, 0.7];
const A: [f64; 7] = [0.5, -0.4, 0.3, -0.2, 0.1, 0.0, -0.1];

#[test]
fn rnea_matches_pinocchio() {
    let m = Model::iiwa14();
    let tau = [
        0.6957205521527924,
        38.80126027299938,
        5.253559339278721,
        -17.274087405896726,
        0.45800662764897376,
        0.21272776703236257,
        0.0003476444193636072,
    ];
    assert_close(
        rnea(&m, &jv(Q_A), &jv(V), &jv(A)).as_slice(),
        &tau,
        1e-9,
        "tau",
    );
    // nle = C q̇ + g
    let nle = [
        -0.17313822097348852,
        39.54687937931525,
        4.98166817866588,
        -17.63516295898226,
        0.4651919800222358,
        0.22042809738339014,
        0.000118978410798093,
    ];
    let z = JointVector::zeros();
    assert_close(rnea(&m, &jv(Q_A), &jv(V), &z).as_slice(), &nle, 1e-9, "nle");
}

#[test]
fn mass_matrix_matches_pinocchio() {
    let want: [[f64; 7]; 7] = [
        [
            1.785032142652538,
            0.4655096676761242,
            0.7711512839608563,
            0.33611990258434793,
            -0.015497743968463937,
            -0.001294638167316633,
            0.0002506140407529521,
        ],
        [
            0.4655096676761242,
            3.3561955514104582,
            0.656496982990169,
            -0.8292353626484662,
            0.012970872717810673,
            0.03286803706423599,
            -0.00011025711727655759,
        ],
        [
            0.7711512839608563,
            0.656496982990169,
            0.48708237116102815,
            -0.013403462364839101,
            0.00137426473748349,
            0.007254489272308907,
            0.00028518466544489793,
        ],
        [
            0.33611990258434793,
            -0.8292353626484662,
            -0.013403462364839101,
            0.6631206337275848,
            -0.020248660335518184,
            -0.01947987453057037,
            8.511777502956293e-05,
        ],
        [
            -0.015497743968463937,
            0.012970872717810673,
            0.00137426473748349,
            -0.020248660335518184,
            0.013111815067412802,
            0.00021888977079701573,
            0.00021324296995788651,
        ],
        [
            -0.001294638167316633,
            0.03286803706423599,
            0.007254489272308907,
            -0.01947987453057037,
            0.00021888977079701573,
            0.010106364188821111,
            7.106561341042708e-08,
        ],
        [
            0.0002506140407529521,
            -0.00011025711727655759,
            0.00028518466544489793,
            8.511777502956293e-05,
            0.00021324296995788651,
            7.106561341042708e-08,
            0.00030600000344930303,
        ],
    ];
    let mm = mass_matrix(&Model::iiwa14(), &jv(Q_A));
    let want = JointMatrix::from_fn(|i, j| want[i][j]);
    for i in 0..7 {
        for j in 0..7 {
            assert!(
                (mm[(i, j)] - want[(i, j)]).abs() < 1e-9,
                "M[{i}][{j}]: got {:.15e} want {:.15e}",
                mm[(i, j)],
                want[(i, j)]
            );
        }
    }
}
