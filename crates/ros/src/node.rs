//! A ROS 2 node over DDS (`ros2-client` on RustDDS): publishers of encoded messages and typed
//! subscriptions, with the QoS classes of [`crate::config::Qos`].
//!
//! Naming follows ROS 2's DDS mapping: the ROS topic `/joint_states` is the DDS topic
//! `rt/joint_states` of type `sensor_msgs::msg::dds_::JointState_`; any ROS 2 node on the same
//! domain id (rmw_cyclonedds, rmw_fastrtps, a `ros2 topic echo`) sees it. Payloads are the CDR
//! of [`crate::cdr`]; RustDDS adds the encapsulation header and fragments samples larger than
//! its fragment size (a 640×480 rgb8 image is 921,600 bytes) into DATA_FRAG submessages.
//!
//! Everything is non-blocking: [`Subscriber::try_take`] returns what has arrived, and a reliable
//! publisher whose window is full waits at most `100 ms` (ros2-client's default) before
//! reporting the sample as not sent.

use crate::config::{Reliability, RosConfig, dds_topic};
use crate::error::{Error, Result};
use crate::msg::{Message, MsgDef};
use crate::sim::{Outgoing, Sink, TopicClass};
use ros2_client::qos::{Durability, History, WhenFull};
use ros2_client::{
    Context, ContextOptions, MessageTypeName, Name, Node, NodeName, NodeOptions, Publisher,
    QosProfile, Subscription,
};
use std::collections::BTreeMap;
use std::marker::PhantomData;

/// A CDR body without its encapsulation header, published as is (RustDDS writes the header).
struct RawBody(Vec<u8>);

impl serde::Serialize for RawBody {
    fn serialize<S: serde::Serializer>(&self, s: S) -> std::result::Result<S::Ok, S::Error> {
        // Bytes have no alignment: a tuple of u8 is the body verbatim.
        use serde::ser::SerializeTuple;
        let mut t = s.serialize_tuple(self.0.len())?;
        for b in &self.0 {
            t.serialize_element(b)?;
        }
        t.end()
    }
}

fn dds_err(what: impl std::fmt::Display, e: impl std::fmt::Display) -> Error {
    Error::Dds(format!("{what}: {e}"))
}

/// The QoS profile of a topic class under `config`.
#[must_use]
pub fn qos(config: &RosConfig, class: TopicClass) -> QosProfile {
    let q = &config.qos;
    let r = match class {
        TopicClass::Image => q.images,
        TopicClass::State => q.state,
        TopicClass::Command => q.commands,
    };
    let p = QosProfile::publisher_default()
        .durability(Durability::Volatile)
        .history(History::KeepLast {
            depth: q.depth as usize,
        });
    match r {
        Reliability::Reliable => p.reliability_reliable(WhenFull::DEFAULT),
        Reliability::BestEffort => p.reliability_best_effort(),
    }
}

/// A ROS 2 node: lazily created publishers (one per topic) and typed subscriptions.
pub struct DdsNode {
    node: Node,
    config: RosConfig,
    publishers: BTreeMap<String, (Publisher<RawBody>, &'static MsgDef)>,
    /// Samples the DDS layer refused (window full, no matched reader is not an error).
    dropped: u64,
}

/// A typed subscription.
pub struct Subscriber<M: Message + 'static> {
    sub: Subscription<M>,
    topic: String,
    _m: PhantomData<M>,
}

impl<M: Message + 'static> Subscriber<M> {
    /// The next received message, `Ok(None)` when nothing is waiting. A sample that does not
    /// decode as `M` (malformed, another type) is an [`Error::Dds`] naming the topic; the
    /// subscription stays usable.
    pub fn try_take(&self) -> Result<Option<M>> {
        match self.sub.take() {
            Ok(m) => Ok(m.map(|(m, _info)| m)),
            Err(e) => Err(dds_err(
                format!("topic {} ({})", self.topic, M::DEF.type_name()),
                e,
            )),
        }
    }

    /// The ROS topic.
    #[must_use]
    pub fn topic(&self) -> &str {
        &self.topic
    }
}

impl DdsNode {
    /// A node named `name` (a ROS base name, e.g. `vservo_sim`) in namespace `/` on the
    /// configured domain.
    pub fn new(name: &str, config: &RosConfig) -> Result<Self> {
        config.validate()?;
        let ctx = Context::with_options(ContextOptions::new().domain_id(config.domain_id))
            .map_err(|e| dds_err(format!("DDS domain {}", config.domain_id), e))?;
        let node_name = NodeName::new("/", name).map_err(|e| dds_err(format!("node {name}"), e))?;
        let node = ctx
            .new_node(node_name, NodeOptions::new().enable_rosout(false))
            .map_err(|e| dds_err(format!("node {name}"), e))?;
        Ok(Self {
            node,
            config: config.clone(),
            publishers: BTreeMap::new(),
            dropped: 0,
        })
    }

    fn topic(
        &mut self,
        topic: &str,
        def: &MsgDef,
        class: TopicClass,
    ) -> Result<ros2_client::dds::rustdds::Topic> {
        let name = Name::parse(topic).map_err(|e| dds_err(format!("topic {topic}"), e))?;
        self.node
            .create_topic(
                &name,
                MessageTypeName::new(def.package, def.name),
                &qos(&self.config, class),
            )
            .map_err(|e| dds_err(format!("topic {}", dds_topic(topic)), e))
    }

    /// Creates the publisher of `topic` now (otherwise [`Sink::send`] creates it on first use),
    /// so that peers can discover it before the first sample.
    pub fn advertise(
        &mut self,
        topic: &str,
        def: &'static MsgDef,
        class: TopicClass,
    ) -> Result<()> {
        if let Some((_, d)) = self.publishers.get(topic) {
            if d.type_name() != def.type_name() {
                return Err(Error::Dds(format!(
                    "topic {topic} already carries {}, not {}",
                    d.type_name(),
                    def.type_name()
                )));
            }
            return Ok(());
        }
        let t = self.topic(topic, def, class)?;
        let p = self
            .node
            .create_publisher::<RawBody>(&t, None)
            .map_err(|e| dds_err(format!("publisher {topic}"), e))?;
        self.publishers.insert(topic.to_string(), (p, def));
        Ok(())
    }

    /// Subscribes to `topic` as `M` with the QoS of `class`.
    pub fn subscribe<M: Message + 'static>(
        &mut self,
        topic: &str,
        class: TopicClass,
    ) -> Result<Subscriber<M>> {
        let t = self.topic(topic, M::DEF, class)?;
        let sub = self
            .node
            .create_subscription::<M>(&t, Some(qos(&self.config, class)))
            .map_err(|e| dds_err(format!("subscription {topic}"), e))?;
        Ok(Subscriber {
            sub,
            topic: topic.to_string(),
            _m: PhantomData,
        })
    }

    /// Publishes a typed message on `topic`.
    pub fn publish<M: Message>(&mut self, topic: &str, class: TopicClass, msg: &M) -> Result<()> {
        let out = Outgoing::new(topic, class, Default::default(), msg)?;
        self.send(&out)
    }

    /// Number of DDS subscriptions matched with the publisher of `topic` (0 if none exists).
    #[must_use]
    pub fn subscription_count(&self, topic: &str) -> usize {
        self.publishers
            .get(topic)
            .map_or(0, |(p, _)| p.get_subscription_count(&self.node))
    }

    /// Samples the DDS layer did not accept so far (reliable window full for 100 ms).
    #[must_use]
    pub fn dropped(&self) -> u64 {
        self.dropped
    }
}

impl Sink for DdsNode {
    fn send(&mut self, msg: &Outgoing) -> Result<()> {
        self.advertise(&msg.topic, msg.def, msg.class)?;
        let Some((p, _)) = self.publishers.get(&msg.topic) else {
            return Err(Error::Dds(format!("no publisher for {}", msg.topic)));
        };
        let body = msg.payload.get(4..).unwrap_or_default().to_vec();
        if let Err(e) = p.publish(RawBody(body)) {
            self.dropped += 1;
            return Err(dds_err(format!("publish on {}", msg.topic), e));
        }
        Ok(())
    }
}
