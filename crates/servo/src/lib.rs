//! vservo-servo (under construction).
