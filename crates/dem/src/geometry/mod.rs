//! Geometric queries: closest points, and the neighbour search that finds sphere pairs in range.

mod closest;
pub mod neighbor;

pub use closest::closest_point_on_triangle;
