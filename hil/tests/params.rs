//! Parameter files: every built-in loads, every value names its source, bad files give errors
//! that point at the line and column.

use std::path::Path;

use rig_hil::params::BUILTIN_NAMES;
use rig_hil::{HilError, Params};

#[test]
fn every_builtin_loads() {
    for name in BUILTIN_NAMES {
        let params = Params::builtin(name).unwrap();
        assert_eq!(params.name, name);
    }
}

/// The words a value's comment starts its provenance with (see the files' header).
// `fitted` lines are written by `rig fit` and say what they were fitted to and what they were.
const PROVENANCE: [&str; 5] = ["source", "derived", "assumed", "convention", "fitted"];

/// Whether a comment opens with where its value comes from: one of [`PROVENANCE`] as its
/// first word (`# assumed: ...`, `# source: ROBOTIS ...`).
fn names_its_provenance(comment: &str) -> bool {
    comment
        .split(|c: char| !c.is_ascii_alphabetic())
        .find(|word| !word.is_empty())
        .is_some_and(|word| PROVENANCE.iter().any(|p| word.eq_ignore_ascii_case(p)))
}

#[test]
fn every_value_line_has_a_source_comment() {
    for name in BUILTIN_NAMES {
        let text = Params::builtin_toml(name).unwrap();
        let mut values = 0;
        for (n, line) in text.lines().enumerate() {
            let code = line.split('#').next().unwrap_or("").trim();
            let Some((key, _)) = code.split_once('=') else {
                continue;
            };
            // Names are labels, not values.
            if matches!(key.trim(), "name" | "description") {
                continue;
            }
            values += 1;
            let comment = line.split_once('#').map(|(_, c)| c).unwrap_or("");
            assert!(
                names_its_provenance(comment),
                "{name}.toml line {}: `{line}` does not open with source, derived, assumed, convention or fitted",
                n + 1
            );
        }
        // Every section's values were seen (the smallest file, diff2, has 49).
        assert!(values >= 45, "{name}.toml: only {values} value lines");
    }
}

#[test]
fn provenance_words_are_whole_words() {
    assert!(names_its_provenance(" Source: ROBOTIS"));
    assert!(names_its_provenance(" derived: 12 V / 4.1 A"));
    assert!(names_its_provenance(" assumed geometry"));
    assert!(!names_its_provenance(" 1 kHz internal step"));
    assert!(!names_its_provenance(" 1 kHz internal step (source: none)"));
    assert!(!names_its_provenance(""));
    assert!(!names_its_provenance(" resources assumedly"));
}

#[test]
fn bad_toml_names_line_and_column() {
    let text =
        Params::builtin_toml("diff2")
            .unwrap()
            .replacen("mass_kg = 3.3", "mass_kg = 3.3.3", 1);
    let err = Params::from_toml_str(&text, Path::new("x.toml")).unwrap_err();
    let expected_line = text
        .lines()
        .position(|l| l.contains("mass_kg = 3.3.3"))
        .unwrap()
        + 1;
    match err {
        HilError::ParamsSyntax {
            line,
            column,
            ref path,
            ..
        } => {
            assert_eq!(path, Path::new("x.toml"));
            assert_eq!(line, expected_line);
            // `mass_kg = 3.3.3`: the parser stops at the second dot, column 14.
            assert_eq!(column, 14, "{err}");
        }
        other => panic!("unexpected {other}"),
    }
    assert!(err
        .to_string()
        .starts_with(&format!("x.toml:{expected_line}:")));
}

#[test]
fn unknown_field_is_an_error_with_its_line() {
    let text =
        Params::builtin_toml("omni3")
            .unwrap()
            .replacen("[body]\n", "[body]\nmas_kg = 3.0\n", 1);
    let err = Params::from_toml_str(&text, Path::new("o.toml")).unwrap_err();
    let expected_line = text.lines().position(|l| l.starts_with("mas_kg")).unwrap() + 1;
    assert!(
        matches!(err, HilError::ParamsSyntax { line, .. } if line == expected_line),
        "{err}"
    );
    assert!(err.to_string().contains("mas_kg"), "{err}");
}

#[test]
fn negative_resistance_is_out_of_range() {
    let text = Params::builtin_toml("diff4").unwrap().replacen(
        "resistance_ohm = 2.9",
        "resistance_ohm = -1.0",
        1,
    );
    let err = Params::from_toml_str(&text, Path::new("d.toml")).unwrap_err();
    assert!(
        matches!(err, HilError::ParamOutOfRange { ref field, value, .. } if field == "motor.resistance_ohm" && value == -1.0),
        "{err}"
    );
}

/// A slip of the exponent is refused, naming the file, the line and the bound.
#[test]
fn an_absurd_mass_is_refused_with_its_line() {
    let text =
        Params::builtin_toml("diff2")
            .unwrap()
            .replacen("mass_kg = 3.3", "mass_kg = 1e300", 1);
    let line = text
        .lines()
        .position(|l| l.starts_with("mass_kg = 1e300"))
        .unwrap()
        + 1;
    let err = Params::from_toml_str(&text, Path::new("d.toml")).unwrap_err();
    assert_eq!(
        err.to_string(),
        format!("d.toml:{line}: body.mass_kg = 1e300 is out of range: must be within (0, 1000] kg")
    );
    // The second [[wheels]] table's key is found there, not in the first.
    let text = Params::builtin_toml("diff2").unwrap();
    let second = text.match_indices("[[wheels]]").nth(1).unwrap().0;
    let (head, tail) = text.split_at(second);
    let tail = tail.replacen("x_m = 0.0", "x_m = nan", 1);
    let text = format!("{head}{tail}");
    let line = head.lines().count()
        + tail
            .lines()
            .position(|l| l.starts_with("x_m = nan"))
            .unwrap()
        + 1;
    let err = Params::from_toml_str(&text, Path::new("d.toml")).unwrap_err();
    assert!(
        err.to_string()
            .starts_with(&format!("d.toml:{line}: wheels[1].x_m = NaN")),
        "{err}"
    );
}

#[test]
fn unknown_name_is_an_error() {
    assert!(matches!(
        Params::load("hex6"),
        Err(HilError::UnknownConfiguration { .. })
    ));
}

#[test]
fn round_trips_through_toml() {
    let params = Params::builtin("mecanum4").unwrap();
    let again = Params::from_toml_str(&params.to_toml().unwrap(), Path::new("again")).unwrap();
    assert_eq!(params, again);
}

#[test]
fn errors_after_multibyte_text_count_characters() {
    // `description = "é" x "…"`: "é" is two bytes but one column, so the stray `x` is column 19.
    let text = Params::builtin_toml("diff2").unwrap().replacen(
        "description = \"",
        "description = \"é\" x \"",
        1,
    );
    let err = Params::from_toml_str(&text, Path::new("u.toml")).unwrap_err();
    let line = text
        .lines()
        .position(|l| l.starts_with("description = "))
        .unwrap()
        + 1;
    assert!(
        matches!(err, HilError::ParamsSyntax { line: l, column: 19, .. } if l == line),
        "{err}"
    );
}

/// A drive module's own motor values: applied to its wheel only, range-checked at their line,
/// and only the ones a module may have of its own.
#[test]
fn a_wheel_may_set_its_own_idle_current_and_frictions() {
    let base = Params::builtin_toml("diff4").unwrap();
    let own = |lines: &str| {
        base.replacen(
            "name = \"M3\"  # rear left\n",
            &format!("name = \"M3\"  # rear left\n{lines}"),
            1,
        )
    };
    let text = own(
        "idle_current_a = 0.2  # assumed: test\nviscous_friction_nm_s_per_rad = 0.05  # assumed: test\n",
    );
    let p = Params::from_toml_str(&text, Path::new("d.toml")).unwrap();
    assert_eq!(p.motor_of(2).idle_current_a, 0.2);
    assert_eq!(p.motor_of(2).viscous_friction_nm_s_per_rad, 0.05);
    assert_eq!(
        p.motor_of(2).coulomb_friction_nm,
        p.motor.coulomb_friction_nm
    );
    for i in [0, 1, 3] {
        assert_eq!(p.motor_of(i), p.motor, "wheel {i}");
    }
    let again = Params::from_toml_str(&p.to_toml().unwrap(), Path::new("again")).unwrap();
    assert_eq!(p, again);

    let text = own("coulomb_friction_nm = -0.1  # assumed: test\n");
    let line = text
        .lines()
        .position(|l| l.starts_with("coulomb_friction_nm = -0.1"))
        .unwrap()
        + 1;
    let err = Params::from_toml_str(&text, Path::new("d.toml")).unwrap_err();
    assert!(
        err.to_string().starts_with(&format!(
            "d.toml:{line}: wheels[2].coulomb_friction_nm = -0.1"
        )),
        "{err}"
    );
    // What every module shares (its electrical constants) is not a wheel's.
    let err = Params::from_toml_str(&own("gear_ratio = 100.0\n"), Path::new("d.toml"))
        .unwrap_err()
        .to_string();
    assert!(err.contains("gear_ratio"), "{err}");
}

#[test]
fn two_wheels_with_one_name_are_refused() {
    let text = Params::builtin_toml("diff4")
        .unwrap()
        .replacen("name = \"M3\"", "name = \"M2\"", 1);
    // Pointed at the second one's line.
    let line = text
        .lines()
        .position(|l| l.starts_with("name = \"M2\"  # rear left"))
        .unwrap()
        + 1;
    let err = Params::from_toml_str(&text, Path::new("d.toml"))
        .unwrap_err()
        .to_string();
    assert_eq!(
        err,
        format!("d.toml:{line}:1: a second wheel named \"M2\": each wheel needs a name of its own"),
    );
}
