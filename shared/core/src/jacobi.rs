//! Jacobi transforms, eq. (18)-(20) and (53): `[rho_1 .. rho_{N-1}, q_c]^T = Phi [p_1 .. p_N]^T`.
//!
//! Every transform here is N x N: N-1 shape rows (each summing to zero, so the Jacobi vectors
//! are invariant under translating all vehicles) completed by the centroid row (1/N each, eq. 19).
//! The paper's `paper3` (eq. 20) and `paper6` (eq. 53), the orthonormal Helmert rows for any
//! N >= 2 (ERRATA item 17) and custom rows from a scenario all share this type.
//! Because the centroid row makes `Phi` invertible, the same matrix converts desired Jacobi
//! vectors `rho_d` into slots (desired positions relative to the formation center) and back.

use nalgebra::{DMatrix, Vector2};

/// Largest accepted condition number of `Phi`: beyond it `Phi^-1 F` amplifies rounding.
pub const MAX_CONDITION_NUMBER: f64 = 1e8;

/// Why a matrix is not a usable Jacobi transform.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum JacobiError {
    /// Fewer than two vehicles: there is no shape.
    #[error("a formation needs at least 2 vehicles, got {n}")]
    TooFewVehicles {
        /// The vehicle count.
        n: usize,
    },
    /// The named transform exists only for one vehicle count.
    #[error("`{name}` is defined for N = {expected} vehicles, the scenario has {actual}")]
    WrongVehicleCount {
        /// Transform name.
        name: &'static str,
        /// Its N.
        expected: usize,
        /// The scenario's N.
        actual: usize,
    },
    /// Custom rows of the wrong shape (need N-1 rows of N entries).
    #[error("expected {expected_rows} shape rows of {n} entries, got {detail}")]
    WrongShape {
        /// N - 1.
        expected_rows: usize,
        /// N.
        n: usize,
        /// What was found.
        detail: String,
    },
    /// An entry is NaN or infinite.
    #[error("row {row}, column {col} is not finite")]
    NotFinite {
        /// 1-based row.
        row: usize,
        /// 1-based column.
        col: usize,
    },
    /// A shape row does not sum to zero, so rho_i would move when the whole fleet translates.
    #[error("shape row {row} sums to {sum}, not 0: it is not translation invariant")]
    NotTranslationInvariant {
        /// 1-based row.
        row: usize,
        /// The row sum.
        sum: f64,
    },
    /// `Phi` (with the centroid row) is singular.
    #[error("the transform is singular: its shape rows are linearly dependent")]
    Singular,
    /// `Phi` is invertible but badly conditioned.
    #[error("the transform is ill-conditioned (condition number {cond:.3e} > {max:.0e})")]
    IllConditioned {
        /// Its 2-norm condition number.
        cond: f64,
        /// The limit, [`MAX_CONDITION_NUMBER`].
        max: f64,
    },
}

/// A validated, invertible N x N Jacobi transform (shape rows + centroid row) and its inverse.
#[derive(Debug, Clone, PartialEq)]
pub struct JacobiTransform {
    form: Form,
}

/// How a transform is held: the paper's and custom rows as matrices, the Helmert rows by their
/// closed form (O(N) to build and to apply instead of O(N^2): at N = 1024 the two dense
/// matrices were 16 MiB in every process and most of a lockstep tick).
#[derive(Debug, Clone, PartialEq)]
enum Form {
    Dense {
        phi: DMatrix<f64>,
        phi_inv: DMatrix<f64>,
    },
    /// `scales[k - 1]` = 1 / sqrt(k (k + 1)), the scale of shape row k = 1..N-1.
    Helmert { scales: Vec<f64> },
}

impl JacobiTransform {
    /// Eq. (20): rho_1 = (p2 - p1)/sqrt 2, rho_2 = p3 - (p1 + p2)/2.
    pub fn paper3() -> Result<Self, JacobiError> {
        let s = std::f64::consts::FRAC_1_SQRT_2;
        Self::from_shape_rows(&[vec![-s, s, 0.0], vec![-0.5, -0.5, 1.0]])
    }

    /// Eq. (53): the paper's six-vehicle transform.
    pub fn paper6() -> Result<Self, JacobiError> {
        let s = std::f64::consts::FRAC_1_SQRT_2;
        Self::from_shape_rows(&[
            vec![-s, s, 0.0, 0.0, 0.0, 0.0],
            vec![0.0, 0.0, s, -s, 0.0, 0.0],
            vec![0.0, 0.0, 0.0, 0.0, s, -s],
            vec![-0.5, -0.5, 0.5, 0.5, 0.0, 0.0],
            vec![0.25, 0.25, 0.25, 0.25, -0.5, -0.5],
        ])
    }

    /// The orthonormal Helmert shape rows for any N >= 2 (ERRATA item 17): row k is
    /// (1, .., 1 [k times], -k, 0, ..) / sqrt(k (k + 1)); completed by the centroid row.
    ///
    /// The shape rows R are orthonormal and orthogonal to the centroid row, so the inverse is
    /// known, Phi^-1 = [R^T | 1] (R R^T = I, R 1 = 0, (1/N) 1^T 1 = 1), and the condition
    /// number is sqrt(N): nothing to check, and no matrix to build. Every process of a fleet
    /// builds its scenario's transform at start-up, and the coordinator applies it twice a tick.
    pub fn helmert(n: usize) -> Result<Self, JacobiError> {
        if n < 2 {
            return Err(JacobiError::TooFewVehicles { n });
        }
        let scales = (1..n)
            .map(|k| 1.0 / ((k * (k + 1)) as f64).sqrt())
            .collect();
        Ok(Self {
            form: Form::Helmert { scales },
        })
    }

    /// The trivial transform of a single vehicle: no shape, the center is the vehicle.
    pub fn single() -> Self {
        Self::dense(
            DMatrix::from_element(1, 1, 1.0),
            DMatrix::from_element(1, 1, 1.0),
        )
    }

    fn dense(phi: DMatrix<f64>, phi_inv: DMatrix<f64>) -> Self {
        Self {
            form: Form::Dense { phi, phi_inv },
        }
    }

    /// A transform from N-1 shape rows of N entries; the centroid row is appended.
    pub fn from_shape_rows(rows: &[Vec<f64>]) -> Result<Self, JacobiError> {
        let n = rows.len() + 1;
        if n < 2 {
            return Err(JacobiError::TooFewVehicles {
                n: rows.first().map_or(0, Vec::len),
            });
        }
        if let Some((i, r)) = rows.iter().enumerate().find(|(_, r)| r.len() != n) {
            return Err(JacobiError::WrongShape {
                expected_rows: n - 1,
                n,
                detail: format!("{} rows, row {} has {} entries", rows.len(), i + 1, r.len()),
            });
        }
        let mut phi = DMatrix::zeros(n, n);
        for (i, row) in rows.iter().enumerate() {
            let mut sum = 0.0;
            let mut scale: f64 = 0.0;
            for (j, &x) in row.iter().enumerate() {
                if !x.is_finite() {
                    return Err(JacobiError::NotFinite {
                        row: i + 1,
                        col: j + 1,
                    });
                }
                phi[(i, j)] = x;
                sum += x;
                scale = scale.max(x.abs());
            }
            if sum.abs() > 1e-9 * scale.max(1e-300) || scale == 0.0 {
                if scale == 0.0 {
                    return Err(JacobiError::Singular);
                }
                return Err(JacobiError::NotTranslationInvariant { row: i + 1, sum });
            }
        }
        for j in 0..n {
            phi[(n - 1, j)] = 1.0 / n as f64;
        }
        let singular_values = phi.clone().svd(false, false).singular_values;
        let max_sv = singular_values.max();
        let min_sv = singular_values.min();
        if min_sv.is_nan() || min_sv <= max_sv * 1e-14 {
            return Err(JacobiError::Singular);
        }
        let cond = max_sv / min_sv;
        if cond > MAX_CONDITION_NUMBER {
            return Err(JacobiError::IllConditioned {
                cond,
                max: MAX_CONDITION_NUMBER,
            });
        }
        let phi_inv = phi.clone().try_inverse().ok_or(JacobiError::Singular)?;
        Ok(Self::dense(phi, phi_inv))
    }

    /// The number of vehicles N.
    pub fn n(&self) -> usize {
        match &self.form {
            Form::Dense { phi, .. } => phi.nrows(),
            Form::Helmert { scales } => scales.len() + 1,
        }
    }

    /// `Phi` (N x N, last row the centroid), built for the asking (O(N^2): for tests and
    /// reports, not for a tick).
    pub fn phi(&self) -> DMatrix<f64> {
        match &self.form {
            Form::Dense { phi, .. } => phi.clone(),
            Form::Helmert { scales } => {
                let n = scales.len() + 1;
                DMatrix::from_fn(n, n, |i, j| helmert_entry(scales, i, j))
            }
        }
    }

    /// `Phi^-1`, built for the asking like [`JacobiTransform::phi`].
    pub fn phi_inv(&self) -> DMatrix<f64> {
        match &self.form {
            Form::Dense { phi_inv, .. } => phi_inv.clone(),
            // [R^T | 1]: entry (j, i) of the inverse is entry (i, j) of a shape row.
            Form::Helmert { scales } => {
                let n = scales.len() + 1;
                DMatrix::from_fn(n, n, |j, i| {
                    if i == n - 1 {
                        1.0
                    } else {
                        helmert_entry(scales, i, j)
                    }
                })
            }
        }
    }

    /// Eq. (18): per-vehicle world vectors (positions, velocities, or forces) to Jacobi
    /// coordinates. Returns the N-1 shape vectors and the center component.
    pub fn forward(&self, p: &[Vector2<f64>]) -> (Vec<Vector2<f64>>, Vector2<f64>) {
        match &self.form {
            Form::Dense { phi, .. } => {
                let mut out = apply(phi, p);
                let center = out.pop().unwrap_or_else(Vector2::zeros);
                (out, center)
            }
            Form::Helmert { scales } => helmert_forward(scales, p),
        }
    }

    /// The inverse of [`JacobiTransform::forward`]: `[p_1 .. p_N]^T = Phi^-1 [rho; q_c]`
    /// (eq. 21, and `U = Phi^-1 F` in Section IV.C).
    pub fn inverse(&self, rho: &[Vector2<f64>], center: Vector2<f64>) -> Vec<Vector2<f64>> {
        match &self.form {
            Form::Dense { phi_inv, .. } => {
                let mut stacked = Vec::with_capacity(rho.len() + 1);
                stacked.extend_from_slice(rho);
                stacked.push(center);
                apply(phi_inv, &stacked)
            }
            Form::Helmert { scales } => helmert_inverse(scales, rho, center),
        }
    }

    /// Slots: each vehicle's desired position relative to the formation center, `Phi^-1 [rho_d; 0]`.
    pub fn slots_from_shape(&self, rho_d: &[Vector2<f64>]) -> Vec<Vector2<f64>> {
        self.inverse(rho_d, Vector2::zeros())
    }

    /// Desired Jacobi vectors from slots (any offset of the slots is ignored).
    pub fn shape_from_slots(&self, slots: &[Vector2<f64>]) -> Vec<Vector2<f64>> {
        self.forward(slots).0
    }

    /// The shape rows as plain vectors (for reports and plots), centroid row included last.
    pub fn rows(&self) -> Vec<Vec<f64>> {
        let phi = self.phi();
        (0..self.n())
            .map(|i| phi.row(i).iter().copied().collect())
            .collect()
    }
}

/// Entry (i, j) of the Helmert `Phi`: shape row k = i + 1 is scale_k on columns j < k and
/// -k scale_k on column k; the last row is the centroid's 1/N.
fn helmert_entry(scales: &[f64], i: usize, j: usize) -> f64 {
    let n = scales.len() + 1;
    if i == n - 1 {
        return 1.0 / n as f64;
    }
    let k = i + 1;
    match j.cmp(&k) {
        std::cmp::Ordering::Less => scales[i],
        std::cmp::Ordering::Equal => -(k as f64) * scales[i],
        std::cmp::Ordering::Greater => 0.0,
    }
}

/// Helmert [`JacobiTransform::forward`] in O(N): rho_k = scale_k (p_1 + .. + p_k - k p_{k+1})
/// (0-based p) from a running sum; the center is summed as `apply` sums the centroid row, so
/// it is the same to the bit as the matrix form's.
fn helmert_forward(scales: &[f64], p: &[Vector2<f64>]) -> (Vec<Vector2<f64>>, Vector2<f64>) {
    let n = scales.len() + 1;
    debug_assert_eq!(p.len(), n);
    let inv_n = 1.0 / n as f64;
    let mut rho = Vec::with_capacity(n.saturating_sub(1));
    let mut prefix = Vector2::zeros();
    let mut center = Vector2::zeros();
    for (j, pj) in p.iter().enumerate() {
        if j > 0 {
            rho.push(scales[j - 1] * (prefix - j as f64 * pj));
        }
        prefix += pj;
        center += inv_n * pj;
    }
    (rho, center)
}

/// Helmert [`JacobiTransform::inverse`] in O(N): p_j = sum_{k > j} scale_k rho_k - j scale_j
/// rho_j + q_c (rho 1-based, the second term for j >= 1), the first from a running sum taken
/// from the last vehicle back.
fn helmert_inverse(
    scales: &[f64],
    rho: &[Vector2<f64>],
    center: Vector2<f64>,
) -> Vec<Vector2<f64>> {
    let n = scales.len() + 1;
    debug_assert_eq!(rho.len(), n - 1);
    let mut out = vec![Vector2::zeros(); n];
    let mut suffix = Vector2::zeros();
    for j in (0..n).rev() {
        let own = if j > 0 {
            -(j as f64) * scales[j - 1] * rho[j - 1]
        } else {
            Vector2::zeros()
        };
        out[j] = suffix + own + center;
        if j > 0 {
            suffix += scales[j - 1] * rho[j - 1];
        }
    }
    out
}

/// `out_i = sum_j m_ij p_j` for 2-vectors; a fixed summation order keeps results identical
/// in every process that runs it.
fn apply(m: &DMatrix<f64>, p: &[Vector2<f64>]) -> Vec<Vector2<f64>> {
    debug_assert_eq!(m.ncols(), p.len());
    (0..m.nrows())
        .map(|i| {
            let mut acc = Vector2::zeros();
            for (j, pj) in p.iter().enumerate() {
                acc += m[(i, j)] * pj;
            }
            acc
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;
    use approx::assert_relative_eq;
    use proptest::prelude::*;

    fn points(n: usize) -> impl Strategy<Value = Vec<Vector2<f64>>> {
        prop::collection::vec((-100.0..100.0f64, -100.0..100.0f64), n)
            .prop_map(|v| v.into_iter().map(|(x, y)| Vector2::new(x, y)).collect())
    }

    fn all_transforms() -> Vec<JacobiTransform> {
        let mut v = vec![
            JacobiTransform::paper3().unwrap(),
            JacobiTransform::paper6().unwrap(),
        ];
        for n in [2, 3, 5, 16, 64] {
            v.push(JacobiTransform::helmert(n).unwrap());
        }
        v
    }

    #[test]
    fn phi_times_its_inverse_is_identity() {
        for t in all_transforms() {
            let id = t.phi() * t.phi_inv();
            let err = (id - DMatrix::<f64>::identity(t.n(), t.n())).abs().max();
            assert!(err < 1e-12, "N = {}: |Phi Phi^-1 - I| = {err}", t.n());
        }
    }

    #[test]
    fn paper3_slots_match_errata_item_15() {
        let t = JacobiTransform::paper3().unwrap();
        let slots = t.slots_from_shape(&[Vector2::new(0.0, 10.0), Vector2::new(30.0, 0.0)]);
        let expected = [(-10.0, -7.0710678), (-10.0, 7.0710678), (20.0, 0.0)];
        for (s, e) in slots.iter().zip(expected) {
            assert_relative_eq!(s.x, e.0, epsilon = 1e-6);
            assert_relative_eq!(s.y, e.1, epsilon = 1e-6);
        }
    }

    #[test]
    fn paper6_slots_match_errata_item_16() {
        let t = JacobiTransform::paper6().unwrap();
        let rho_d = [
            (0.0, 30.0),
            (20.0, 20.0),
            (-20.0, 20.0),
            (0.0, 0.0),
            (0.0, 0.0),
        ]
        .map(|(x, y)| Vector2::new(x, y));
        let slots = t.slots_from_shape(&rho_d);
        let e = 14.142135623730951;
        let expected = [
            (0.0, -21.213203),
            (0.0, 21.213203),
            (e, e),
            (-e, -e),
            (-e, e),
            (e, -e),
        ];
        for (s, x) in slots.iter().zip(expected) {
            assert_relative_eq!(s.x, x.0, epsilon = 1e-5);
            assert_relative_eq!(s.y, x.1, epsilon = 1e-5);
        }
    }

    #[test]
    fn helmert_shape_rows_are_orthonormal() {
        let t = JacobiTransform::helmert(7).unwrap();
        for i in 0..6 {
            for j in 0..6 {
                let dot = t.phi().row(i).dot(&t.phi().row(j));
                assert_relative_eq!(dot, if i == j { 1.0 } else { 0.0 }, epsilon = 1e-12);
            }
        }
    }

    #[test]
    fn helmert_closed_form_inverse_matches_the_general_construction() {
        for n in [2, 3, 6, 17, 64] {
            let direct = JacobiTransform::helmert(n).unwrap();
            let rows: Vec<Vec<f64>> = (0..n - 1)
                .map(|i| direct.phi().row(i).iter().copied().collect())
                .collect();
            let general = JacobiTransform::from_shape_rows(&rows).unwrap();
            assert_relative_eq!(direct.phi(), general.phi(), epsilon = 1e-12);
            assert_relative_eq!(direct.phi_inv(), general.phi_inv(), epsilon = 1e-9);
            let identity = direct.phi() * direct.phi_inv();
            assert_relative_eq!(identity, DMatrix::identity(n, n), epsilon = 1e-12);
        }
    }

    #[test]
    fn bad_rows_are_rejected_with_the_reason() {
        assert!(matches!(
            JacobiTransform::from_shape_rows(&[vec![1.0, 1.0, 0.0], vec![-0.5, -0.5, 1.0]]),
            Err(JacobiError::NotTranslationInvariant { row: 1, .. })
        ));
        assert_eq!(
            JacobiTransform::from_shape_rows(&[vec![-1.0, 1.0, 0.0], vec![-2.0, 2.0, 0.0]]),
            Err(JacobiError::Singular)
        );
        assert!(matches!(
            JacobiTransform::from_shape_rows(&[
                vec![-1.0, 1.0, 0.0],
                vec![-1.0, 1.0 + 1e-10, -1e-10]
            ]),
            Err(JacobiError::IllConditioned { .. }) | Err(JacobiError::Singular)
        ));
        assert!(matches!(
            JacobiTransform::from_shape_rows(&[vec![-1.0, 1.0], vec![0.0, 0.0]]),
            Err(JacobiError::WrongShape { .. })
        ));
        assert!(matches!(
            JacobiTransform::from_shape_rows(&[vec![f64::NAN, 1.0, 0.0], vec![-0.5, -0.5, 1.0]]),
            Err(JacobiError::NotFinite { row: 1, col: 1 })
        ));
        assert_eq!(
            JacobiTransform::helmert(1),
            Err(JacobiError::TooFewVehicles { n: 1 })
        );
    }

    proptest! {
        #[test]
        fn forward_then_inverse_round_trips(p in points(6), which in 0usize..3) {
            let t = match which { 0 => JacobiTransform::paper6().unwrap(), 1 => JacobiTransform::helmert(6).unwrap(),
                _ => JacobiTransform::from_shape_rows(&[
                    vec![1.0, -1.0, 0.0, 0.0, 0.0, 0.0], vec![0.0, 2.0, -1.0, -1.0, 0.0, 0.0],
                    vec![0.0, 0.0, 0.0, 1.0, -1.0, 0.0], vec![0.5, 0.0, 0.0, 0.0, 0.0, -0.5],
                    vec![1.0, 1.0, 1.0, 1.0, -2.0, -2.0]]).unwrap() };
            let (rho, qc) = t.forward(&p);
            let back = t.inverse(&rho, qc);
            for (a, b) in p.iter().zip(&back) {
                prop_assert!((a - b).norm() < 1e-9);
            }
        }

        #[test]
        fn helmert_closed_form_applies_as_its_matrices_do(
            n in 2usize..40,
            raw in prop::collection::vec((-1e3..1e3f64, -1e3..1e3f64), 40),
        ) {
            let t = JacobiTransform::helmert(n).unwrap();
            let p: Vec<_> = raw[..n].iter().map(|&(x, y)| Vector2::new(x, y)).collect();
            let mut by_matrix = apply(&t.phi(), &p);
            let center_by_matrix = by_matrix.pop().unwrap();
            let (rho, center) = t.forward(&p);
            // The center is summed as the matrix form sums it: the same to the bit.
            prop_assert_eq!(center, center_by_matrix);
            for (a, b) in rho.iter().zip(&by_matrix) {
                prop_assert!((a - b).norm() < 1e-9, "forward: {a:?} vs {b:?}");
            }
            let mut stacked = rho.clone();
            stacked.push(center);
            let back_by_matrix = apply(&t.phi_inv(), &stacked);
            for (a, b) in t.inverse(&rho, center).iter().zip(&back_by_matrix) {
                prop_assert!((a - b).norm() < 1e-9, "inverse: {a:?} vs {b:?}");
            }
        }

        #[test]
        fn shape_is_invariant_under_translation(p in points(3), dx in -1e3..1e3f64, dy in -1e3..1e3f64) {
            for t in [JacobiTransform::paper3().unwrap(), JacobiTransform::helmert(3).unwrap()] {
                let shifted: Vec<_> = p.iter().map(|q| q + Vector2::new(dx, dy)).collect();
                let (rho_a, qc_a) = t.forward(&p);
                let (rho_b, qc_b) = t.forward(&shifted);
                for (a, b) in rho_a.iter().zip(&rho_b) {
                    prop_assert!((a - b).norm() < 1e-9);
                }
                prop_assert!((qc_b - qc_a - Vector2::new(dx, dy)).norm() < 1e-9);
            }
        }
    }
}
