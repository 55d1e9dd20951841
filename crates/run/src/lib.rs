//! # vservo-run: the closed loop (work in progress).
