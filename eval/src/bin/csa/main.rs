//! The `csa` command line.

fn main() {}
