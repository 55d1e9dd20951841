//! vservo-plan (under construction).
