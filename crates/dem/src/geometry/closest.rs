//! Closest point on a triangle (Ericson, Real-Time Collision Detection, §5.1.5).

use crate::math::Vec3;

/// The point of triangle (a, b, c) closest to `p`.
#[inline]
pub fn closest_point_on_triangle(p: &Vec3, a: &Vec3, b: &Vec3, c: &Vec3) -> Vec3 {
    let ab = b - a;
    let ac = c - a;
    let ap = p - a;
    let d1 = ab.dot(&ap);
    let d2 = ac.dot(&ap);
    if d1 <= 0.0 && d2 <= 0.0 {
        return *a;
    }
    let bp = p - b;
    let d3 = ab.dot(&bp);
    let d4 = ac.dot(&bp);
    if d3 >= 0.0 && d4 <= d3 {
        return *b;
    }
    let vc = d1 * d4 - d3 * d2;
    if vc <= 0.0 && d1 >= 0.0 && d3 <= 0.0 {
        let v = d1 / (d1 - d3);
        return a + ab * v;
    }
    let cp = p - c;
    let d5 = ab.dot(&cp);
    let d6 = ac.dot(&cp);
    if d6 >= 0.0 && d5 <= d6 {
        return *c;
    }
    let vb = d5 * d2 - d1 * d6;
    if vb <= 0.0 && d2 >= 0.0 && d6 <= 0.0 {
        let w = d2 / (d2 - d6);
        return a + ac * w;
    }
    let va = d3 * d6 - d5 * d4;
    if va <= 0.0 && (d4 - d3) >= 0.0 && (d5 - d6) >= 0.0 {
        let w = (d4 - d3) / ((d4 - d3) + (d5 - d6));
        return b + (c - b) * w;
    }
    let denom = 1.0 / (va + vb + vc);
    let v = vb * denom;
    let w = vc * denom;
    a + ab * v + ac * w
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    proptest! {
        #[test]
        fn closest_point_is_no_farther_than_any_sampled_point(
            p in prop::array::uniform3(-2.0f64..2.0),
            q in prop::array::uniform3(-1.0f64..1.0),
            r in prop::array::uniform3(-1.0f64..1.0),
        ) {
            let a = Vec3::zeros();
            let b = Vec3::from(q);
            let c = Vec3::from(r);
            prop_assume!((b - a).cross(&(c - a)).norm() > 1e-3);
            let p = Vec3::from(p);
            let x = closest_point_on_triangle(&p, &a, &b, &c);
            let d = (p - x).norm();
            for i in 0..=20 {
                for j in 0..=(20 - i) {
                    let s = a + (b - a) * (i as f64 / 20.0) + (c - a) * (j as f64 / 20.0);
                    prop_assert!(d <= (p - s).norm() + 1e-9);
                }
            }
        }
    }
}
