//! The small fixed-size linear algebra Bouguet's rectification needs: 3×3 products, inverse,
//! transpose, cross product and OpenCV's `cv::Rodrigues` in both directions.

/// A row-major 3×3 matrix.
pub type Mat3 = [[f64; 3]; 3];
/// A 3-vector.
pub type Vec3 = [f64; 3];

/// The identity.
pub const IDENTITY: Mat3 = [[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]];

/// `a · b`.
pub fn mul(a: &Mat3, b: &Mat3) -> Mat3 {
    let mut out = [[0.0; 3]; 3];
    for (i, row) in out.iter_mut().enumerate() {
        for (j, v) in row.iter_mut().enumerate() {
            *v = a[i][0] * b[0][j] + a[i][1] * b[1][j] + a[i][2] * b[2][j];
        }
    }
    out
}

/// `a · v`.
pub fn mul_vec(a: &Mat3, v: &Vec3) -> Vec3 {
    [0, 1, 2].map(|i| a[i][0] * v[0] + a[i][1] * v[1] + a[i][2] * v[2])
}

/// `aᵀ`.
pub fn transpose(a: &Mat3) -> Mat3 {
    [0, 1, 2].map(|i| [a[0][i], a[1][i], a[2][i]])
}

/// `a × b`.
pub fn cross(a: &Vec3, b: &Vec3) -> Vec3 {
    [a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0]]
}

/// Euclidean norm.
pub fn norm(v: &Vec3) -> f64 {
    (v[0] * v[0] + v[1] * v[1] + v[2] * v[2]).sqrt()
}

/// `a⁻¹` by the adjugate; `None` when `a` is singular.
pub fn inverse(a: &Mat3) -> Option<Mat3> {
    let d = det(a);
    if d == 0.0 || !d.is_finite() {
        return None;
    }
    Some([0, 1, 2].map(|i| [0, 1, 2].map(|j| cofactor(a, j, i) / d)))
}

/// The cofactor of entry `(i, j)`.
fn cofactor(a: &Mat3, i: usize, j: usize) -> f64 {
    let (r0, r1, c0, c1) = ((i + 1) % 3, (i + 2) % 3, (j + 1) % 3, (j + 2) % 3);
    a[r0][c0] * a[r1][c1] - a[r0][c1] * a[r1][c0]
}

/// The determinant.
pub fn det(a: &Mat3) -> f64 {
    a[0][0] * cofactor(a, 0, 0) + a[0][1] * cofactor(a, 0, 1) + a[0][2] * cofactor(a, 0, 2)
}

/// Rotation vector → matrix, as `cv::Rodrigues`: `R = cos θ·I + (1 − cos θ)·r̂r̂ᵀ + sin θ·[r̂]×`.
pub fn rodrigues_to_matrix(r: &Vec3) -> Mat3 {
    let theta = norm(r);
    if theta < f64::EPSILON {
        return IDENTITY;
    }
    let (c, s) = (theta.cos(), theta.sin());
    let c1 = 1.0 - c;
    let u = r.map(|v| v / theta);
    let skew = [[0.0, -u[2], u[1]], [u[2], 0.0, -u[0]], [-u[1], u[0], 0.0]];
    [0, 1, 2].map(|i| [0, 1, 2].map(|j| (if i == j { c } else { 0.0 }) + c1 * u[i] * u[j] + s * skew[i][j]))
}

/// Rotation matrix → vector, as `cv::Rodrigues` (for a rotation matrix; OpenCV first
/// re-orthonormalises by SVD, which changes an orthonormal input only at rounding level).
pub fn rodrigues_to_vector(m: &Mat3) -> Vec3 {
    let (rx, ry, rz) = (m[2][1] - m[1][2], m[0][2] - m[2][0], m[1][0] - m[0][1]);
    let s = ((rx * rx + ry * ry + rz * rz) * 0.25).sqrt();
    let c = ((m[0][0] + m[1][1] + m[2][2] - 1.0) * 0.5).clamp(-1.0, 1.0);
    let theta = c.acos();
    if s >= 1e-5 {
        let k = theta / (2.0 * s);
        return [rx * k, ry * k, rz * k];
    }
    if c > 0.0 {
        return [0.0; 3];
    }
    // θ close to π: the axis from the diagonal
    let axis = |d: f64| ((d + 1.0) * 0.5).max(0.0).sqrt();
    let rx = axis(m[0][0]);
    let ry = axis(m[1][1]) * if m[0][1] < 0.0 { -1.0 } else { 1.0 };
    let mut rz = axis(m[2][2]) * if m[0][2] < 0.0 { -1.0 } else { 1.0 };
    if rx.abs() < ry.abs() && rx.abs() < rz.abs() && (m[1][2] > 0.0) != (ry * rz > 0.0) {
        rz = -rz;
    }
    let v = [rx, ry, rz];
    let k = theta / norm(&v);
    v.map(|x| x * k)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn rodrigues_round_trips_and_inverse_inverts() {
        for r in [[0.01, -0.02, 0.03], [0.5, 0.1, -0.2], [0.0, 0.0, 0.0], [3.0, 0.1, 0.0]] {
            let m = rodrigues_to_matrix(&r);
            let back = rodrigues_to_vector(&m);
            for k in 0..3 {
                assert!((back[k] - r[k]).abs() < 1e-9, "{r:?} -> {back:?}");
            }
            let p = mul(&m, &transpose(&m));
            let i = mul(&m, &inverse(&m).unwrap());
            for a in 0..3 {
                for b in 0..3 {
                    assert!((p[a][b] - IDENTITY[a][b]).abs() < 1e-12 && (i[a][b] - IDENTITY[a][b]).abs() < 1e-12);
                }
            }
        }
        assert!(inverse(&[[1.0, 2.0, 3.0], [2.0, 4.0, 6.0], [0.0, 0.0, 1.0]]).is_none());
    }
}
