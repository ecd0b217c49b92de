//! Unit tests (core only, no `std`): the estimators against a simulated Hall wheel, the PI loop and the
//! built-in controller against small plant models written here.

mod builtin;
mod estimator;
mod pi;
mod sim;
