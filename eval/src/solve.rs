//! Running the scripted solvers over many seeds (`csa solve`).
