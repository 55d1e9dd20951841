//! vservo-vision (under construction).
