//! The contact law: EDEM's Hertz–Mindlin (no slip) with tangential history, Coulomb cap and rolling
//! friction. One function, [`hertz_mindlin`], serves sphere–sphere and sphere–wall contacts alike.

mod hertz_mindlin;

pub use hertz_mindlin::{ContactHistory, ContactInput, ContactOutput, hertz_mindlin};
