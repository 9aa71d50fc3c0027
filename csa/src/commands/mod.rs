//! One module per command: its flags and its handler, `run`.

pub mod calibrate;
pub mod conformance;
pub mod docs;
pub mod export;
pub mod list;
pub mod merge;
pub mod profile;
pub mod replay;
pub mod rollout;
pub mod run;
pub mod solve;
pub mod status;
pub mod sweep;
pub mod unit;
