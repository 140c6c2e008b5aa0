//! ROS 2 endpoints on a zenoh session, as rmw_zenoh (Jazzy) makes them: a node with its
//! liveliness token, publishers that put CDR on the topic's key expression with the rmw
//! attachment and hold an `MP` token, and subscriptions that hold an `MS` token and hand raw
//! payloads to the caller's thread through a bounded queue.
//!
//! A subscription never blocks zenoh: when its queue is full the sample is dropped and counted
//! ([`Subscription::overflowed`]), so a flood cannot back up into the network stack or starve
//! the bridge loop.

use std::marker::PhantomData;
use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::mpsc::{sync_channel, Receiver, TrySendError};
use std::sync::Arc;

use zenoh::liveliness::LivelinessToken;
use zenoh::pubsub::{Publisher as ZPublisher, Subscriber as ZSubscriber};
use zenoh::{Session, Wait};

use crate::clock::realtime_now_ns;
use crate::ros2::attachment::{gid_for_token, Attachment, GID_LEN};
use crate::ros2::keyexpr::{topic_key_expr, Endpoint, EntityKind, KeyExprError, NodeIdentity, Qos};
use crate::ros2::msg::{encode, Message};

/// A zenoh or naming failure while setting up or using an endpoint.
#[derive(Debug, thiserror::Error)]
pub enum ZenohError {
    /// A name does not make a valid key expression or token.
    #[error(transparent)]
    KeyExpr(#[from] KeyExprError),
    /// zenoh refused an operation.
    #[error("zenoh: {what}: {why}")]
    Zenoh {
        /// What was being done.
        what: String,
        /// zenoh's reason.
        why: String,
    },
}

fn zerr(what: impl Into<String>) -> impl FnOnce(zenoh::Error) -> ZenohError {
    let what = what.into();
    move |e| ZenohError::Zenoh {
        what,
        why: e.to_string(),
    }
}

/// A ROS 2 node on a zenoh session; endpoints are made from it.
pub struct RosNode {
    session: Session,
    identity: NodeIdentity,
    next_entity: u64,
    _token: LivelinessToken,
}

impl RosNode {
    /// Declares the node `name` in `namespace` on domain `domain_id` (node id 0, default
    /// enclave).
    ///
    /// # Errors
    /// [`ZenohError`] for a bad name or a refused token.
    pub fn new(
        session: Session,
        domain_id: u32,
        namespace: &str,
        name: &str,
    ) -> Result<Self, ZenohError> {
        let identity = NodeIdentity {
            domain_id,
            zid: session.zid().to_string(),
            node_id: 0,
            enclave: "/".into(),
            namespace: namespace.into(),
            name: name.into(),
        };
        let key = identity.node_token()?;
        let token = session
            .liveliness()
            .declare_token(key.clone())
            .wait()
            .map_err(zerr(format!("liveliness token {key}")))?;
        Ok(Self {
            session,
            identity,
            next_entity: 1,
            _token: token,
        })
    }

    /// The session.
    #[must_use]
    pub fn session(&self) -> &Session {
        &self.session
    }

    fn endpoint<M: Message>(
        &mut self,
        topic: &str,
        kind: EntityKind,
    ) -> Result<(String, String, LivelinessToken), ZenohError> {
        let key = topic_key_expr(
            self.identity.domain_id,
            topic,
            M::type_name(),
            &M::type_hash(),
        )?;
        let ep = Endpoint {
            entity_id: self.next_entity,
            kind,
            topic,
            ros_type: M::type_name(),
            hash: M::type_hash(),
            qos: Qos::DEFAULT,
        };
        self.next_entity += 1;
        let token_key = self.identity.endpoint_token(&ep)?;
        let token = self
            .session
            .liveliness()
            .declare_token(token_key.clone())
            .wait()
            .map_err(zerr(format!("liveliness token {token_key}")))?;
        Ok((key, token_key, token))
    }

    /// A publisher of `M` on `topic`.
    ///
    /// # Errors
    /// [`ZenohError`] for a bad topic name or a refused declaration.
    pub fn publisher<M: Message>(&mut self, topic: &str) -> Result<RosPublisher<M>, ZenohError> {
        let (key, token_key, token) = self.endpoint::<M>(topic, EntityKind::Publisher)?;
        let publisher = self
            .session
            .declare_publisher(key.clone())
            .wait()
            .map_err(zerr(format!("publisher on {key}")))?;
        Ok(RosPublisher {
            key,
            publisher,
            gid: gid_for_token(&token_key),
            sequence_number: 0,
            _token: token,
            _msg: PhantomData,
        })
    }

    /// A subscription to `M` on `topic` whose queue holds `queue` samples.
    ///
    /// # Errors
    /// [`ZenohError`] for a bad topic name or a refused declaration.
    pub fn subscription<M: Message>(
        &mut self,
        topic: &str,
        queue: usize,
    ) -> Result<Subscription, ZenohError> {
        let (key, _, token) = self.endpoint::<M>(topic, EntityKind::Subscription)?;
        let (tx, rx) = sync_channel::<Vec<u8>>(queue);
        let overflow = Arc::new(AtomicU64::new(0));
        let counter = Arc::clone(&overflow);
        let subscriber = self
            .session
            .declare_subscriber(key.clone())
            .callback(move |sample| {
                let bytes = sample.payload().to_bytes().into_owned();
                if let Err(TrySendError::Full(_)) = tx.try_send(bytes) {
                    counter.fetch_add(1, Ordering::Relaxed);
                }
            })
            .wait()
            .map_err(zerr(format!("subscriber on {key}")))?;
        Ok(Subscription {
            key,
            rx,
            overflow,
            _subscriber: subscriber,
            _token: token,
        })
    }
}

/// A ROS 2 publisher of `M`.
pub struct RosPublisher<M: Message> {
    key: String,
    publisher: ZPublisher<'static>,
    gid: [u8; GID_LEN],
    sequence_number: i64,
    _token: LivelinessToken,
    _msg: PhantomData<fn(&M)>,
}

impl<M: Message> RosPublisher<M> {
    /// The key expression samples are put on.
    #[must_use]
    pub fn key(&self) -> &str {
        &self.key
    }

    /// Puts `msg` with the next sequence number and the system clock as source time stamp.
    /// zenoh drops rather than blocks when a peer cannot keep up.
    ///
    /// # Errors
    /// [`ZenohError::Zenoh`] when zenoh refuses the put.
    pub fn publish(&mut self, msg: &M) -> Result<(), ZenohError> {
        self.sequence_number += 1;
        let attachment = Attachment {
            sequence_number: self.sequence_number,
            source_timestamp_ns: realtime_now_ns(),
            source_gid: self.gid,
        };
        self.publisher
            .put(encode(msg))
            .attachment(attachment.encode().to_vec())
            .wait()
            .map_err(zerr(format!("put on {}", self.key)))
    }
}

/// A ROS 2 subscription: raw CDR payloads, in arrival order.
pub struct Subscription {
    key: String,
    rx: Receiver<Vec<u8>>,
    overflow: Arc<AtomicU64>,
    _subscriber: ZSubscriber<()>,
    _token: LivelinessToken,
}

impl Subscription {
    /// The key expression subscribed to.
    #[must_use]
    pub fn key(&self) -> &str {
        &self.key
    }

    /// The next payload, if one is waiting.
    #[must_use]
    pub fn try_next(&self) -> Option<Vec<u8>> {
        self.rx.try_recv().ok()
    }

    /// Samples dropped so far because the queue was full.
    #[must_use]
    pub fn overflowed(&self) -> u64 {
        self.overflow.load(Ordering::Relaxed)
    }
}
