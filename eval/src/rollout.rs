//! Recording one episode as frames and a trajectory (`csa rollout`).
