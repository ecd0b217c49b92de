//! Multi-sphere clump templates. A clump is a rigid union of possibly overlapping spheres; its mass,
//! centre of mass and inertia are those of the union (overlaps counted once), integrated on a grid.

use crate::math::{Mat3, Quat, Real, Vec3};

/// Mass properties of a rigid body.
#[derive(Clone, Debug, PartialEq)]
pub struct MassProperties {
    /// Volume of the union (m³).
    pub volume_m3: Real,
    /// Mass (kg).
    pub mass_kg: Real,
    /// Centre of mass in the input frame (m).
    pub centre_m: Vec3,
    /// Inertia tensor about the centre of mass, in the input frame (kg·m²).
    pub inertia_kg_m2: Mat3,
}

/// Mass properties of the union of spheres (`centres` in m, `radii` in m) at uniform density (kg/m³),
/// by midpoint-rule integration on a regular grid of `resolution` cells along the longest side of the
/// bounding box (cubic cells). The error of volume and inertia falls as resolution⁻² for smooth
/// unions; 96 cells give better than 0.1 % on a 3-sphere billet.
pub fn mass_properties_of_union(
    centres: &[Vec3],
    radii: &[Real],
    density_kg_m3: Real,
    resolution: usize,
) -> MassProperties {
    assert_eq!(centres.len(), radii.len());
    assert!(!centres.is_empty());
    if centres.len() == 1 {
        // Exact for a single sphere.
        let r = radii[0];
        let v = 4.0 / 3.0 * crate::math::PI * r * r * r;
        let m = v * density_kg_m3;
        return MassProperties {
            volume_m3: v,
            mass_kg: m,
            centre_m: centres[0],
            inertia_kg_m2: Mat3::identity() * (0.4 * m * r * r),
        };
    }
    let mut lo = Vec3::repeat(Real::INFINITY);
    let mut hi = Vec3::repeat(Real::NEG_INFINITY);
    for (c, &r) in centres.iter().zip(radii) {
        lo = lo.inf(&(c - Vec3::repeat(r)));
        hi = hi.sup(&(c + Vec3::repeat(r)));
    }
    let ext = hi - lo;
    let h = ext.max() / resolution.max(4) as Real;
    let n = ext.map(|e| (e / h).ceil().max(1.0) as usize);
    // Centre the grid on the bounding box so that symmetric unions are sampled symmetrically.
    let lo = (lo + hi) * 0.5 - n.map(|k| k as Real) * (0.5 * h);
    let cell_v = h * h * h;
    let mut vol = 0.0;
    let mut first = Vec3::zeros();
    let mut second = Mat3::zeros(); // Σ p pᵀ
    let r2: Vec<Real> = radii.iter().map(|r| r * r).collect();
    for ix in 0..n.x {
        let x = lo.x + (ix as Real + 0.5) * h;
        for iy in 0..n.y {
            let y = lo.y + (iy as Real + 0.5) * h;
            for iz in 0..n.z {
                let z = lo.z + (iz as Real + 0.5) * h;
                let p = Vec3::new(x, y, z);
                if centres.iter().zip(&r2).any(|(c, r2)| (p - c).norm_squared() <= *r2) {
                    vol += cell_v;
                    first += p * cell_v;
                    second += p * p.transpose() * cell_v;
                }
            }
        }
    }
    let com = first / vol;
    // Second moment about the centre, then I = tr(S) 1 − S; each cell also carries its own h²/6 · dV.
    let s = second / vol - com * com.transpose() + Mat3::identity() * (h * h / 12.0);
    let inertia_unit = Mat3::identity() * s.trace() - s;
    let mass = vol * density_kg_m3;
    MassProperties { volume_m3: vol, mass_kg: mass, centre_m: com, inertia_kg_m2: inertia_unit * mass }
}

/// A rigid clump template in its principal body frame: sphere offsets from the centre of mass along
/// the principal axes, the principal moments, and the rotation from the frame it was described in.
#[derive(Clone, Debug, PartialEq)]
pub struct ClumpTemplate {
    /// Sphere centres in the principal body frame, relative to the centre of mass (m).
    pub offsets: Vec<Vec3>,
    /// Sphere radii (m).
    pub radii: Vec<Real>,
    /// Mass (kg).
    pub mass_kg: Real,
    /// Principal moments of inertia (kg·m²), in the order of the body axes.
    pub principal_inertia: Vec3,
    /// Rotation from the principal body frame to the frame the template was described in.
    pub to_design: Quat,
    /// Centre of mass in the design frame (m).
    pub design_centre: Vec3,
}

impl ClumpTemplate {
    /// A single sphere of radius `r` (m) and density (kg/m³).
    pub fn sphere(radius_m: Real, density_kg_m3: Real) -> Self {
        Self::from_spheres(&[Vec3::zeros()], &[radius_m], density_kg_m3, 1)
    }

    /// A clump of `count` equal spheres of diameter `d` (m) in a row along the design x axis, the outer
    /// centres at ±(length − d)/2 (the paper's billet: 3 spheres, length 50 mm).
    pub fn row(count: usize, diameter_m: Real, length_m: Real, density_kg_m3: Real, resolution: usize) -> Self {
        assert!(count >= 1);
        let r = 0.5 * diameter_m;
        let half = 0.5 * (length_m - diameter_m).max(0.0);
        let centres: Vec<Vec3> = (0..count)
            .map(|k| {
                let s = if count == 1 { 0.0 } else { -half + 2.0 * half * k as Real / (count - 1) as Real };
                Vec3::new(s, 0.0, 0.0)
            })
            .collect();
        Self::from_spheres(&centres, &vec![r; count], density_kg_m3, resolution)
    }

    /// A row of `count` equal spheres of diameter `d` (m) like [`ClumpTemplate::row`], bent at its middle by
    /// `bend_deg` (degrees): a sphere at distance s along the straight row's x axis sits at
    /// (s cos(β/2), |s| sin(β/2), 0) of the design frame, so each half is tilted by β/2 from the straight
    /// axis, both in the xy plane, and the axes of the two halves meet at the middle at the angle β (the
    /// outer centres keep their distance (length − d)/2 from the middle). β = 0 is the straight row.
    pub fn bent_row(
        count: usize,
        diameter_m: Real,
        length_m: Real,
        bend_deg: Real,
        density_kg_m3: Real,
        resolution: usize,
    ) -> Self {
        assert!(count >= 1);
        let r = 0.5 * diameter_m;
        let half = 0.5 * (length_m - diameter_m).max(0.0);
        let (sb, cb) = (0.5 * bend_deg.to_radians()).sin_cos();
        let centres: Vec<Vec3> = (0..count)
            .map(|k| {
                let s = if count == 1 { 0.0 } else { -half + 2.0 * half * k as Real / (count - 1) as Real };
                Vec3::new(s * cb, s.abs() * sb, 0.0)
            })
            .collect();
        Self::from_spheres(&centres, &vec![r; count], density_kg_m3, resolution)
    }

    /// A clump from sphere centres and radii in a design frame (m), uniform density (kg/m³); mass
    /// properties by [`mass_properties_of_union`] at `resolution`.
    pub fn from_spheres(centres: &[Vec3], radii: &[Real], density_kg_m3: Real, resolution: usize) -> Self {
        let mp = mass_properties_of_union(centres, radii, density_kg_m3, resolution);
        let eig = nalgebra::SymmetricEigen::new(mp.inertia_kg_m2);
        // Sort axes by moment for a deterministic frame; make the frame right-handed.
        let mut idx = [0usize, 1, 2];
        idx.sort_by(|&a, &b| eig.eigenvalues[a].total_cmp(&eig.eigenvalues[b]));
        let mut axes = Mat3::zeros();
        for (col, &k) in idx.iter().enumerate() {
            let mut v: Vec3 = eig.eigenvectors.column(k).into_owned();
            // Deterministic sign: largest component positive.
            let imax = v.iamax();
            if v[imax] < 0.0 {
                v = -v;
            }
            axes.set_column(col, &v);
        }
        if axes.determinant() < 0.0 {
            let c: Vec3 = -axes.column(2).into_owned();
            axes.set_column(2, &c);
        }
        let rot = nalgebra::Rotation3::from_matrix_unchecked(axes);
        let to_design = Quat::from_rotation_matrix(&rot);
        let principal = Vec3::new(eig.eigenvalues[idx[0]], eig.eigenvalues[idx[1]], eig.eigenvalues[idx[2]]);
        let offsets = centres.iter().map(|c| to_design.inverse_transform_vector(&(c - mp.centre_m))).collect();
        Self {
            offsets,
            radii: radii.to_vec(),
            mass_kg: mp.mass_kg,
            principal_inertia: principal,
            to_design,
            design_centre: mp.centre_m,
        }
    }

    /// Number of spheres.
    pub fn len(&self) -> usize {
        self.radii.len()
    }

    /// Whether the template has no sphere (never true for a built template).
    pub fn is_empty(&self) -> bool {
        self.radii.is_empty()
    }

    /// Radius of the sphere that bounds the clump about its centre of mass (m).
    pub fn bounding_radius(&self) -> Real {
        self.offsets.iter().zip(&self.radii).map(|(o, r)| o.norm() + r).fold(0.0, Real::max)
    }

    /// Smallest sphere radius (m).
    pub fn min_radius(&self) -> Real {
        self.radii.iter().copied().fold(Real::INFINITY, Real::min)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn single_sphere_is_exact() {
        let t = ClumpTemplate::sphere(0.01, 1000.0);
        let m = 1000.0 * 4.0 / 3.0 * crate::math::PI * 1e-6;
        assert!((t.mass_kg - m).abs() < 1e-15);
        assert!((t.principal_inertia.x - 0.4 * m * 1e-4).abs() < 1e-18);
    }

    #[test]
    fn two_disjoint_spheres_match_parallel_axis() {
        let r = 0.01;
        let c = [Vec3::new(-0.02, 0.0, 0.0), Vec3::new(0.02, 0.0, 0.0)];
        let mp = mass_properties_of_union(&c, &[r, r], 1000.0, 160);
        let m1 = 1000.0 * 4.0 / 3.0 * crate::math::PI * r * r * r;
        assert!((mp.mass_kg / (2.0 * m1) - 1.0).abs() < 2e-3, "{}", mp.mass_kg / (2.0 * m1));
        let iyy = 2.0 * (0.4 * m1 * r * r + m1 * 0.02 * 0.02);
        assert!((mp.inertia_kg_m2[(1, 1)] / iyy - 1.0).abs() < 3e-3);
        assert!(mp.centre_m.norm() < 1e-6);
    }
}
