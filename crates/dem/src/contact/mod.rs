//! The contact law: EDEM's Hertz–Mindlin (no slip) with tangential history, Coulomb cap and rolling
//! friction. One function, [`hertz_mindlin`], serves sphere–sphere and sphere–wall contacts alike;
//! the world evaluates sphere–sphere contacts in batches with the same arithmetic (`batch`).

pub(crate) mod batch;
mod hertz_mindlin;

pub use hertz_mindlin::{ContactHistory, ContactInput, ContactOutput, hertz_mindlin};
