//! The model's results are pinned: every configuration on the square and the square with turns
//! gives the per-wheel figures recorded before the model's step was reworked for speed, to
//! 1e-9 relative (float rounding of a reordered sum, not a change of the equations).
//!
//! The parameter files are the ones in `tests/golden/`, copies of the configurations as they
//! stood when the figures were recorded, so that refitting the shipped files does not move them.
//! When the equations change on purpose, the failure message prints the new table to paste.

use std::path::Path;

use rig_hil::energy::energy_at_voltage;
use rig_hil::params::BUILTIN_NAMES;
use rig_hil::{Params, Simulator, Trajectory};

/// Relative tolerance: float rounding only.
const RELATIVE: f64 = 1e-9;

/// One wheel's figures on one run.
#[derive(Debug, Clone, Copy)]
struct WheelFigures {
    /// Mean |module current| over the ticks, A.
    mean_abs_current_a: f64,
    /// Mean |winding current| over the ticks, A.
    mean_abs_motor_current_a: f64,
    /// `∫ |U·I| dt` of the module, J.
    energy_absolute_j: f64,
    /// `∫ U·I dt` of the module, J.
    energy_signed_j: f64,
}

/// (configuration, path, per wheel: mean |I| A, mean |I_motor| A, |E| J, E J, then the final
/// pose x m, y m, yaw rad).
type Row = (&'static str, &'static str, &'static [[f64; 4]], [f64; 3]);

const GOLDEN: &[Row] = &[
    (
        "diff2",
        "square",
        &[
            [
                2.2233833579611376e-1,
                1.4399189529057718e-1,
                6.859858896267477e1,
                6.668853109584853e1,
            ],
            [
                2.143353757789284e-1,
                1.3716565387414761e-1,
                6.612903556057164e1,
                6.395822386670264e1,
            ],
        ],
        [
            3.09966485130985e-4,
            -2.0605972750694116e-4,
            4.712716781376928e0,
        ],
    ),
    (
        "diff2",
        "square-turns",
        &[
            [
                2.2233833579611376e-1,
                1.4399189529057718e-1,
                6.859858896267477e1,
                6.668853109584853e1,
            ],
            [
                2.143353757789284e-1,
                1.3716565387414761e-1,
                6.612903556057164e1,
                6.395822386670264e1,
            ],
        ],
        [
            3.09966485130985e-4,
            -2.0605972750694116e-4,
            4.712716781376928e0,
        ],
    ),
    (
        "diff4",
        "square",
        &[
            [
                2.4325184161620736e-1,
                2.0746258355476427e-1,
                7.505579134645315e1,
                7.404397328070426e1,
            ],
            [
                2.3972655312938715e-1,
                2.0416093425130022e-1,
                7.396795782519037e1,
                7.267978695622817e1,
            ],
            [
                2.4325184161620736e-1,
                2.0746258355476427e-1,
                7.505579134645315e1,
                7.404397328070426e1,
            ],
            [
                2.3972655312938715e-1,
                2.0416093425130022e-1,
                7.396795782519037e1,
                7.267978695622817e1,
            ],
        ],
        [
            -1.6195689901263167e-3,
            1.9498286131885965e-3,
            4.709859897070003e0,
        ],
    ),
    (
        "diff4",
        "square-turns",
        &[
            [
                2.4325184161620736e-1,
                2.0746258355476427e-1,
                7.505579134645315e1,
                7.404397328070426e1,
            ],
            [
                2.3972655312938715e-1,
                2.0416093425130022e-1,
                7.396795782519037e1,
                7.267978695622817e1,
            ],
            [
                2.4325184161620736e-1,
                2.0746258355476427e-1,
                7.505579134645315e1,
                7.404397328070426e1,
            ],
            [
                2.3972655312938715e-1,
                2.0416093425130022e-1,
                7.396795782519037e1,
                7.267978695622817e1,
            ],
        ],
        [
            -1.6195689901263167e-3,
            1.9498286131885965e-3,
            4.709859897070003e0,
        ],
    ),
    (
        "omni3",
        "square",
        &[
            [
                3.3632918750880814e-1,
                3.230825086252097e-1,
                8.477133170506494e1,
                8.385780311284749e1,
            ],
            [
                2.2501225189972404e-1,
                2.1174001877665632e-1,
                5.671494616978004e1,
                5.5935154343898425e1,
            ],
            [
                3.344278009852781e-1,
                3.211108479431472e-1,
                8.429206820526255e1,
                8.395918778164123e1,
            ],
        ],
        [
            1.3691086656537203e-3,
            1.1248886754084207e-4,
            2.0800973020864777e-4,
        ],
    ),
    (
        "omni3",
        "square-turns",
        &[
            [
                3.680183029481925e-1,
                3.5494843704957796e-1,
                1.1355907800132769e2,
                1.107468432001739e2,
            ],
            [
                3.965058350179571e-2,
                2.6231413501795663e-2,
                1.2234571576315265e1,
                1.2234571576315265e1,
            ],
            [
                3.6726731753914965e-1,
                3.541243937310195e-1,
                1.133273389551297e2,
                1.1230028418063944e2,
            ],
        ],
        [
            5.051362606457533e-5,
            6.963347568618429e-3,
            4.711854359505226e0,
        ],
    ),
    (
        "omni4",
        "square",
        &[
            [
                2.533362850488511e-1,
                1.3256425516323922e-1,
                6.3844827453323944e1,
                6.3385522810704835e1,
            ],
            [
                2.506856027896521e-1,
                1.2980498193158962e-1,
                6.3176696483071005e1,
                6.280746898512842e1,
            ],
            [
                2.506856027896516e-1,
                1.2980498193159487e-1,
                6.31766964830698e1,
                6.2807468985127215e1,
            ],
            [
                2.533362850488508e-1,
                1.3256425516323445e-1,
                6.3844827453321166e1,
                6.338552281070205e1,
            ],
        ],
        [
            -2.0141472772589084e-14,
            -8.42204058471918e-5,
            3.1775486182334243e-16,
        ],
    ),
    (
        "omni4",
        "square-turns",
        &[
            [
                2.535095088385212e-1,
                1.3383512764077526e-1,
                7.821684651047737e1,
                7.629939346095186e1,
            ],
            [
                2.50974748752062e-1,
                1.3086861363511096e-1,
                7.743467024299764e1,
                7.634880301624338e1,
            ],
            [
                2.541278423278744e-1,
                1.3445346113012982e-1,
                7.840765185862278e1,
                7.648501450248429e1,
            ],
            [
                2.5035975402128346e-1,
                1.3025373260120474e-1,
                7.724489516897442e1,
                7.615856366382884e1,
            ],
        ],
        [
            9.328068221110811e-4,
            6.6986767660687455e-3,
            4.7130000000000924e0,
        ],
    ),
    (
        "mecanum4",
        "square",
        &[
            [
                2.754528861127466e-1,
                2.7135801144504906e-1,
                6.94262885967795e1,
                6.841978685003296e1,
            ],
            [
                2.6885540363631577e-1,
                2.647526561021583e-1,
                6.776332716376977e1,
                6.715757990443899e1,
            ],
            [
                2.6885540363631577e-1,
                2.6475265610215826e-1,
                6.776332716376976e1,
                6.715757990443898e1,
            ],
            [
                2.7545288611274665e-1,
                2.7135801144504906e-1,
                6.94262885967795e1,
                6.841978685003296e1,
            ],
        ],
        [
            -2.1746013910822752e-14,
            2.0578737679791538e-4,
            -1.9263616089966055e-16,
        ],
    ),
    (
        "mecanum4",
        "square-turns",
        &[
            [
                1.550390464392644e-1,
                1.5102699377564385e-1,
                4.783798207979356e1,
                4.400275305235923e1,
            ],
            [
                1.6042399735512627e-1,
                1.5636853638779236e-1,
                4.949967023341066e1,
                4.74012306710823e1,
            ],
            [
                1.5902078531797825e-1,
                1.550087326543576e-1,
                4.906701871593512e1,
                4.521595385009067e1,
            ],
            [
                1.6532975470778963e-1,
                1.6127429374045507e-1,
                5.101384049024267e1,
                4.895065632258362e1,
            ],
        ],
        [
            -2.1998553668837913e-2,
            3.334690606673949e-2,
            4.672799907107551e0,
        ],
    ),
];

fn run(name: &str, path: &str) -> (Vec<WheelFigures>, [f64; 3]) {
    let file = Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("tests/golden")
        .join(format!("{name}.toml"));
    let params = Params::from_file(&file).expect("golden parameters load");
    let trajectory = Trajectory::load(path, &params).expect("built-in path");
    let series = Simulator::new(&params, &trajectory)
        .expect("path is feasible")
        .run()
        .expect("runs");
    let n = series.len() as f64;
    let wheels = series
        .wheels
        .iter()
        .map(|w| {
            let e = energy_at_voltage(&series.time_s, series.supply_voltage_v, &w.current_a)
                .expect("energy of a run");
            WheelFigures {
                mean_abs_current_a: w.current_a.iter().map(|i| i.abs()).sum::<f64>() / n,
                mean_abs_motor_current_a: w.motor_current_a.iter().map(|i| i.abs()).sum::<f64>()
                    / n,
                energy_absolute_j: e.absolute_j,
                energy_signed_j: e.signed_j,
            }
        })
        .collect();
    let pose = series.pose_world.last().expect("a run has ticks");
    (wheels, [pose.x, pose.y, pose.z])
}

fn close(a: f64, b: f64) -> bool {
    (a - b).abs() <= RELATIVE * a.abs().max(b.abs()).max(1e-12)
}

#[test]
fn square_runs_give_the_recorded_currents_and_energies() {
    let mut table = String::new();
    let mut mismatches = Vec::new();
    for name in BUILTIN_NAMES {
        for path in ["square", "square-turns"] {
            let (wheels, pose) = run(name, path);
            table.push_str(&format!(
                "    (\n        \"{name}\",\n        \"{path}\",\n        &[\n"
            ));
            for w in &wheels {
                table.push_str(&format!(
                    "            [{:e}, {:e}, {:e}, {:e}],\n",
                    w.mean_abs_current_a,
                    w.mean_abs_motor_current_a,
                    w.energy_absolute_j,
                    w.energy_signed_j
                ));
            }
            table.push_str(&format!(
                "        ],\n        [{:e}, {:e}, {:e}],\n    ),\n",
                pose[0], pose[1], pose[2]
            ));
            let Some(row) = GOLDEN.iter().find(|r| r.0 == name && r.1 == path) else {
                mismatches.push(format!("{name} {path}: not recorded"));
                continue;
            };
            if row.2.len() != wheels.len() {
                mismatches.push(format!("{name} {path}: wheel count"));
                continue;
            }
            for (k, (w, g)) in wheels.iter().zip(row.2).enumerate() {
                let got = [
                    w.mean_abs_current_a,
                    w.mean_abs_motor_current_a,
                    w.energy_absolute_j,
                    w.energy_signed_j,
                ];
                for (what, (a, b)) in ["mean |I|", "mean |I_motor|", "|E|", "E"]
                    .iter()
                    .zip(got.iter().zip(g))
                {
                    if !close(*a, *b) {
                        mismatches.push(format!(
                            "{name} {path} wheel {}: {what} {a:e}, recorded {b:e}",
                            k + 1
                        ));
                    }
                }
            }
            for (axis, (a, b)) in ["x", "y", "yaw"].iter().zip(pose.iter().zip(&row.3)) {
                // A pose near zero is compared absolutely (1e-9 m or rad).
                if (a - b).abs() > RELATIVE * a.abs().max(b.abs()).max(1.0) {
                    mismatches.push(format!("{name} {path}: final {axis} {a:e}, recorded {b:e}"));
                }
            }
        }
    }
    assert!(
        mismatches.is_empty(),
        "{}\n\nthe figures now:\n{table}",
        mismatches.join("\n")
    );
}
