//! Legacy VTK (ASCII PolyData) snapshots of the spheres, for ParaView: one point per sphere with its
//! radius (m), velocity (m/s), angular velocity (rad/s) and body id as point data. In ParaView, apply
//! the "Glyph" filter with a sphere source, scale by `radius` and factor 2 (glyph diameter).

use crate::pipeline::DemWorld;
use std::fmt::Write as _;

/// The world's spheres as a legacy VTK PolyData file (text).
pub fn spheres_polydata(world: &DemWorld) -> String {
    let n = world.sphere_count();
    let mut s = String::with_capacity(n * 160 + 512);
    let _ = writeln!(s, "# vtk DataFile Version 3.0\ncanetwin-dem t = {:.9} s\nASCII\nDATASET POLYDATA", world.time());
    let _ = writeln!(s, "POINTS {n} double");
    let spheres: Vec<_> = world.spheres().collect();
    for (p, _, _) in &spheres {
        let _ = writeln!(s, "{:e} {:e} {:e}", p.x, p.y, p.z);
    }
    let _ = writeln!(s, "VERTICES {n} {}", 2 * n);
    for k in 0..n {
        let _ = writeln!(s, "1 {k}");
    }
    let _ = writeln!(s, "POINT_DATA {n}\nSCALARS radius double 1\nLOOKUP_TABLE default");
    for (_, r, _) in &spheres {
        let _ = writeln!(s, "{r:e}");
    }
    let states: Vec<_> = (0..world.body_count()).map(|k| world.body_state_at(k)).collect();
    let _ = writeln!(s, "SCALARS body_id double 1\nLOOKUP_TABLE default");
    for (_, _, b) in &spheres {
        let _ = writeln!(s, "{}", states[*b].id);
    }
    let _ = writeln!(s, "VECTORS velocity double");
    for (p, _, b) in &spheres {
        let st = &states[*b];
        let v = st.velocity + st.omega.cross(&(p - st.position));
        let _ = writeln!(s, "{:e} {:e} {:e}", v.x, v.y, v.z);
    }
    let _ = writeln!(s, "VECTORS angular_velocity double");
    for (_, _, b) in &spheres {
        let w = states[*b].omega;
        let _ = writeln!(s, "{:e} {:e} {:e}", w.x, w.y, w.z);
    }
    s
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::bench::BenchCase;

    #[test]
    fn snapshot_lists_every_sphere_once() {
        let w = BenchCase::Clump200.build(1);
        let v = spheres_polydata(&w);
        assert!(v.starts_with("# vtk DataFile Version 3.0\n"));
        assert!(v.contains("POINTS 600 double\n"));
        assert!(v.contains("VERTICES 600 1200\n"));
        assert_eq!(v.lines().filter(|l| l.starts_with("1 ")).count(), 600);
    }
}
