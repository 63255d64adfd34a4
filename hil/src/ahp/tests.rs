//! AHP against hand-checked and numpy-checked figures, the example file, and refusals.

use approx::assert_relative_eq;

use super::*;

fn matrix(rows: &[&[f64]]) -> PairwiseMatrix {
    PairwiseMatrix::new(rows.iter().map(|r| r.to_vec()).collect(), "test").unwrap()
}

/// `A·w = λ·w` row by row: checks the eigenpair without trusting the iteration.
fn assert_eigenpair(m: &PairwiseMatrix, p: &Priorities) {
    let n = m.len();
    for i in 0..n {
        let row: f64 = (0..n)
            .map(|j| m.get(i, j).unwrap_or(f64::NAN) * p.weights[j])
            .sum();
        assert_relative_eq!(
            row,
            p.consistency.lambda_max * p.weights[i],
            max_relative = 1e-10
        );
    }
    assert_relative_eq!(p.weights.iter().sum::<f64>(), 1.0, epsilon = 1e-12);
}

#[test]
fn saaty_three_by_three() {
    // [[1,3,5],[1/3,1,3],[1/5,1/3,1]]: weights 0.637, 0.258, 0.105, λmax 3.039,
    // CI = 0.039/2 = 0.0193, CR = 0.0193/0.58 = 0.033 (cross-checked with numpy's eig:
    // 0.636986, 0.258285, 0.104729, λ 3.038511, CR 0.033199).
    let m = matrix(&[
        &[1.0, 3.0, 5.0],
        &[1.0 / 3.0, 1.0, 3.0],
        &[0.2, 1.0 / 3.0, 1.0],
    ]);
    let p = priorities(&m);
    assert_eigenpair(&m, &p);
    for (w, expected) in p.weights.iter().zip([0.636986, 0.258285, 0.104729]) {
        assert_relative_eq!(*w, expected, epsilon = 1e-6);
    }
    assert_relative_eq!(p.consistency.lambda_max, 3.038511, epsilon = 1e-6);
    assert_relative_eq!(p.consistency.ci, 0.019256, epsilon = 1e-6);
    assert_relative_eq!(p.consistency.cr, 0.033199, epsilon = 1e-6);
    assert!(p.consistency.consistent);
}

#[test]
fn a_second_three_by_three() {
    // [[1,1/3,1/2],[3,1,3],[2,1/3,1]] (numpy: 0.157056, 0.593634, 0.249311, λ 3.053622,
    // CI 0.026811, CR 0.046225).
    let m = matrix(&[
        &[1.0, 1.0 / 3.0, 0.5],
        &[3.0, 1.0, 3.0],
        &[2.0, 1.0 / 3.0, 1.0],
    ]);
    let p = priorities(&m);
    assert_eigenpair(&m, &p);
    for (w, expected) in p.weights.iter().zip([0.157056, 0.593634, 0.249311]) {
        assert_relative_eq!(*w, expected, epsilon = 1e-6);
    }
    assert_relative_eq!(p.consistency.lambda_max, 3.053622, epsilon = 1e-6);
    assert_relative_eq!(p.consistency.cr, 0.046225, epsilon = 1e-6);
}

#[test]
fn a_consistent_matrix_gives_its_weights_back() {
    // a_ij = w_i/w_j has eigenvector w with λ = n exactly: CI = CR = 0.
    let weights = [0.4, 0.3, 0.2, 0.1];
    let m = PairwiseMatrix::from_weights(&weights, "consistent").unwrap();
    let p = priorities(&m);
    for (w, expected) in p.weights.iter().zip(weights) {
        assert_relative_eq!(*w, expected, epsilon = 1e-12);
    }
    assert_relative_eq!(p.consistency.lambda_max, 4.0, epsilon = 1e-12);
    assert!(p.consistency.cr.abs() < 1e-12);
}

#[test]
fn an_inconsistent_matrix_is_flagged() {
    // A beats B 9:1, B beats C 9:1, yet C beats A 9:1: by symmetry w = 1/3 each and
    // λ = 1 + 9 + 1/9 = 10.111, CI = 3.556, CR = 6.13.
    let m = matrix(&[
        &[1.0, 9.0, 1.0 / 9.0],
        &[1.0 / 9.0, 1.0, 9.0],
        &[9.0, 1.0 / 9.0, 1.0],
    ]);
    let p = priorities(&m);
    assert_relative_eq!(p.consistency.lambda_max, 10.0 + 1.0 / 9.0, epsilon = 1e-9);
    assert_relative_eq!(p.consistency.cr, 6.130268, epsilon = 1e-6);
    assert!(!p.consistency.consistent);
}

#[test]
fn bad_matrices_are_refused() {
    let err = |rows: &[&[f64]]| {
        PairwiseMatrix::new(rows.iter().map(|r| r.to_vec()).collect(), "criteria")
            .unwrap_err()
            .to_string()
    };
    assert_eq!(
        err(&[&[1.0, 3.0], &[3.0, 1.0]]),
        "criteria: entry (2, 1) = 3 but (1, 2) = 3; they must be reciprocals (product 9)"
    );
    assert_eq!(
        err(&[&[1.0, 12.0], &[1.0 / 12.0, 1.0]]),
        "criteria: entry (1, 2) = 12 is outside Saaty's scale 1/9..9"
    );
    assert_eq!(
        err(&[&[1.0, -2.0], &[-0.5, 1.0]]),
        "criteria: entry (1, 2) = -2 is outside Saaty's scale 1/9..9"
    );
    assert_eq!(
        err(&[&[2.0, 1.0], &[1.0, 1.0]]),
        "criteria: diagonal entry (1, 1) = 2; an item compared with itself is 1"
    );
    assert_eq!(
        err(&[&[1.0, 1.0], &[1.0]]),
        "criteria: row 2 has 1 entries, the matrix has 2 rows"
    );
    assert_eq!(err(&[]), "criteria: nothing to compare");
    // Rounded reciprocals pass: 0.333 for 1/3.
    matrix(&[&[1.0, 3.0], &[0.333, 1.0]]);
}

fn example() -> Problem {
    let path = Path::new(env!("CARGO_MANIFEST_DIR")).join("../configs/ahp-example.toml");
    Problem::from_file(&path).unwrap()
}

#[test]
fn the_example_file_ranks_the_five_configurations() {
    // Expected figures from numpy's eig on the same file (priorities ∝ 1/E for energy).
    let ranking = example().rank();
    let weights: Vec<f64> = ranking.criteria.iter().map(|c| c.weight).collect();
    for (w, expected) in weights.iter().zip([0.4030, 0.2444, 0.1367, 0.0791, 0.1367]) {
        assert_relative_eq!(*w, expected, epsilon = 1e-4);
    }
    assert_relative_eq!(ranking.cr, 0.0074, epsilon = 1e-4);
    assert!(ranking.consistent);
    let order: Vec<(&str, usize)> = ranking
        .alternatives
        .iter()
        .map(|a| (a.name.as_str(), a.rank))
        .collect();
    assert_eq!(
        order,
        [
            ("omni4", 1),
            ("mecanum4", 2),
            ("diff2", 3),
            ("omni3", 4),
            ("diff4", 5)
        ]
    );
    for (a, expected) in ranking
        .alternatives
        .iter()
        .zip([0.2388, 0.2023, 0.1929, 0.1898, 0.1763])
    {
        assert_relative_eq!(a.score, expected, epsilon = 1e-4);
    }
    let energy = &ranking.criteria[0];
    assert_eq!(energy.consistency, None);
    assert_relative_eq!(energy.priorities[0], 0.3028, epsilon = 1e-4);
    let json = serde_json::to_value(&ranking).unwrap();
    assert_eq!(json["alternatives"][0]["name"], "omni4");
    assert!(json["criteria"][1]["consistency"]["cr"].is_number());
}

#[test]
fn measured_energies_replace_the_example_values() {
    // Lower is better: priorities ∝ 1/E. E = 10, 20, 20, 40, 40 J → 1/E sums to 0.25:
    // 0.4, 0.2, 0.2, 0.1, 0.1.
    let mut problem = example();
    let measured: Vec<(String, f64)> = [("diff2", 10.0), ("diff4", 20.0), ("omni3", 20.0)]
        .into_iter()
        .chain([("omni4", 40.0), ("mecanum4", 40.0)])
        .map(|(n, e)| (n.to_owned(), e))
        .collect();
    problem
        .set_values("energy", &measured, Better::Lower)
        .unwrap();
    let ranking = problem.rank();
    for (p, expected) in ranking.criteria[0]
        .priorities
        .iter()
        .zip([0.4, 0.2, 0.2, 0.1, 0.1])
    {
        assert_relative_eq!(*p, expected, epsilon = 1e-12);
    }
    let err = problem
        .set_values("energy", &measured[..4], Better::Lower)
        .unwrap_err();
    assert_eq!(
        err.to_string(),
        "energy: alternative `mecanum4` has no value"
    );
    assert!(problem
        .set_values("speed", &measured, Better::Lower)
        .is_err());
}

const SMALL: &str = r#"alternatives = ["a", "b"]
[criteria]
names = ["energy", "mobility"]
pairwise = [[1, 3], ["1/3", 1]]
[scores.energy]
better = "lower"
values = [1.0, 2.0]
[scores.mobility]
pairwise = [[1, 2], [0.5, 1]]
"#;

#[test]
fn toml_errors_point_at_the_value() {
    let origin = Path::new("ahp.toml");
    assert!(Problem::from_toml_str(SMALL, origin).is_ok());
    let err = |text: &str| {
        Problem::from_toml_str(text, origin)
            .unwrap_err()
            .to_string()
    };
    assert_eq!(
        err(&SMALL.replace("[0.5, 1]", "[0.5, 11]")),
        "ahp.toml:9:27: scores.mobility: entry (2, 2) = 11 is outside Saaty's scale 1/9..9"
    );
    assert_eq!(
        err(&SMALL.replace("[[1, 2], [0.5, 1]]", "[[1, 2], [2, 1]]")),
        "ahp.toml:9:22: scores.mobility: entry (2, 1) = 2 but (1, 2) = 2; they must be reciprocals (product 4)"
    );
    assert_eq!(
        err(&SMALL.replace("\"1/3\"", "\"one third\"")),
        "ahp.toml:4:22: judgement `one third` is neither a number nor a fraction like 1/3"
    );
    assert_eq!(
        err(&SMALL.replace("values = [1.0, 2.0]", "values = [1.0, -2.0]")),
        "ahp.toml:7:16: scores.energy: value 2 = -2; scores by value must be positive"
    );
    assert!(err(&SMALL.replace("[scores.mobility]", "[scores.speed]"))
        .contains("criterion `mobility` has no [scores.mobility]"));
    assert!(
        err(&SMALL.replace("pairwise = [[1, 3]", "pairwise = [[1 3]")).starts_with("ahp.toml:4:")
    );
}
