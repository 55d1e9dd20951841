//! `tf2_msgs`: the `/tf` and `/tf_static` message.

use super::geometry_msgs::TransformStamped;
use super::message;
use serde::{Deserialize, Serialize};

/// `tf2_msgs/msg/TFMessage`: a batch of parent → child transforms.
#[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize)]
pub struct TFMessage {
    /// The transforms.
    pub transforms: Vec<TransformStamped>,
}
message!(
    TFMessage,
    "tf2_msgs",
    "TFMessage",
    "geometry_msgs/TransformStamped[] transforms\n",
    [TransformStamped]
);
