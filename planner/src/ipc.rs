//! iceoryx2 wiring of the planner: one node, the DESIGN "IPC" services under a configurable
//! prefix (`lbrgrasp/…` by default; every test uses its own so tests never see each other), with
//! the creator QoS from `shared::msg::SERVICE_*` (realtime-and-ipc.md §1.2–§1.4).
//!
//! Payloads are small `Copy` types, so publishing is `send_copy` and receiving copies the payload
//! out of shared memory and validates it before anyone looks at it; an invalid sample is counted
//! and dropped, never trusted.

use iceoryx2::port::publisher::Publisher;
use iceoryx2::port::subscriber::Subscriber;
use iceoryx2::prelude::*;
use lbrgrasp_shared::ipc::{open_service, OpenService, Payload};
use lbrgrasp_shared::msg::{self, ServiceSpec};
use std::fmt::Debug;
use std::time::Duration;

/// The iceoryx2 service flavour: inter-process shared memory, single-threaded ports.
pub type Svc = ipc::Service;

/// IPC set-up or transfer failure (iceoryx2's error, formatted).
#[derive(Clone, Debug, PartialEq, Eq, thiserror::Error)]
pub enum IpcError {
    /// The prefix is not a valid service-name prefix.
    #[error("invalid prefix \"{0}\": use 1–64 characters of [A-Za-z0-9_.-/], no leading or trailing '/'")]
    BadPrefix(String),
    /// Creating the node, opening a service or creating a port failed.
    #[error(transparent)]
    Setup(#[from] lbrgrasp_shared::ipc::IpcError),
    /// Sending failed.
    #[error("send on {name}: {why}")]
    Send {
        /// Full service name.
        name: String,
        /// iceoryx2's reason.
        why: String,
    },
    /// Receiving failed.
    #[error("receive on {name}: {why}")]
    Receive {
        /// Full service name.
        name: String,
        /// iceoryx2's reason.
        why: String,
    },
    /// The process received SIGINT/SIGTERM.
    #[error("terminated by signal")]
    Terminated,
}

/// A checked service prefix such as "lbrgrasp" or "test-1234-daemon".
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct Prefix(String);

impl Prefix {
    /// Checks the characters (iceoryx2 service names are file-name-like).
    pub fn new(p: &str) -> Result<Self, IpcError> {
        let ok = !p.is_empty()
            && p.len() <= 64
            && !p.starts_with('/')
            && !p.ends_with('/')
            && p.chars()
                .all(|c| c.is_ascii_alphanumeric() || "_.-/".contains(c));
        if ok {
            Ok(Self(p.to_string()))
        } else {
            Err(IpcError::BadPrefix(p.to_string()))
        }
    }

    /// The prefix text.
    pub fn as_str(&self) -> &str {
        &self.0
    }

    /// Full service name for a spec, e.g. "lbrgrasp/vision/query".
    pub fn service(&self, spec: &ServiceSpec) -> String {
        lbrgrasp_shared::ipc::service_name(&self.0, spec)
    }
}

impl Default for Prefix {
    fn default() -> Self {
        Self(msg::DEFAULT_PREFIX.to_string())
    }
}

/// A process's iceoryx2 node plus the prefix its services live under.
pub struct Bus {
    node: Node<Svc>,
    prefix: Prefix,
}

/// Publisher of one service.
pub struct Pub<T: Debug + ZeroCopySend + Copy + 'static> {
    name: String,
    port: Publisher<Svc, T, ()>,
    // Keeps the service alive as long as the port.
    _svc: iceoryx2::service::port_factory::publish_subscribe::PortFactory<Svc, T, ()>,
}

/// Subscriber of one service.
pub struct Sub<T: Debug + ZeroCopySend + Copy + 'static> {
    name: String,
    port: Subscriber<Svc, T, ()>,
    _svc: iceoryx2::service::port_factory::publish_subscribe::PortFactory<Svc, T, ()>,
}

impl Bus {
    /// Creates a node named `name` (shown by `iox2 node list`).
    pub fn new(name: &str, prefix: Prefix) -> Result<Self, IpcError> {
        // iceoryx2 warns on stderr that no config file exists; defaults are what we want.
        // `IOX2_LOG_LEVEL` still overrides this.
        set_log_level_from_env_or(LogLevel::Error);
        let node = lbrgrasp_shared::ipc::node(Some(name))?;
        Ok(Self { node, prefix })
    }

    /// The prefix.
    pub fn prefix(&self) -> &Prefix {
        &self.prefix
    }

    fn service<T: Payload>(&self, spec: &ServiceSpec) -> Result<OpenService<T>, IpcError> {
        Ok(open_service::<T>(&self.node, self.prefix.as_str(), spec)?)
    }

    /// A publisher on `spec`.
    pub fn publisher<T: Debug + ZeroCopySend + Copy + 'static>(
        &self,
        spec: &ServiceSpec,
    ) -> Result<Pub<T>, IpcError> {
        let svc = self.service::<T>(spec)?;
        let port = svc.publisher()?;
        let (name, factory) = svc.into_parts();
        Ok(Pub {
            name,
            port,
            _svc: factory,
        })
    }

    /// A subscriber on `spec`.
    pub fn subscriber<T: Debug + ZeroCopySend + Copy + 'static>(
        &self,
        spec: &ServiceSpec,
    ) -> Result<Sub<T>, IpcError> {
        let svc = self.service::<T>(spec)?;
        let port = svc.subscriber()?;
        let (name, factory) = svc.into_parts();
        Ok(Sub {
            name,
            port,
            _svc: factory,
        })
    }

    /// Sleeps up to `d`; `Err(Terminated)` after SIGINT/SIGTERM.
    /// A signal that interrupts the wait (SIGCONT after a stall, SIGCHLD) is not a termination
    /// request: only iceoryx2's `TerminationRequest` (SIGINT/SIGTERM) ends the daemon.
    pub fn wait(&self, d: Duration) -> Result<(), IpcError> {
        match self.node.wait(d) {
            Ok(()) => Ok(()),
            Err(iceoryx2::node::NodeWaitFailure::Interrupt) => Ok(()),
            Err(_) => Err(IpcError::Terminated),
        }
    }
}

impl<T: Debug + ZeroCopySend + Copy + 'static> Pub<T> {
    /// Publishes a copy of `v`; returns the number of subscribers reached.
    pub fn send(&self, v: T) -> Result<usize, IpcError> {
        self.port.send_copy(v).map_err(|e| IpcError::Send {
            name: self.name.clone(),
            why: format!("{e:?}"),
        })
    }

    /// Connects subscribers that appeared since the last send and hands them the history
    /// (iceoryx2 does this only inside send/loan otherwise; a late vision node would never get
    /// the current query). Cheap when nothing changed.
    pub fn update_connections(&self) -> Result<(), IpcError> {
        use iceoryx2::port::update_connections::UpdateConnections;
        self.port.update_connections().map_err(|e| IpcError::Send {
            name: self.name.clone(),
            why: format!("{e:?}"),
        })
    }

    /// Full service name.
    pub fn name(&self) -> &str {
        &self.name
    }
}

impl<T: Debug + ZeroCopySend + Copy + 'static> Sub<T> {
    /// The next sample, copied out of shared memory; `Ok(None)` when none is waiting.
    pub fn recv(&self) -> Result<Option<T>, IpcError> {
        match self.port.receive() {
            Ok(Some(s)) => Ok(Some(*s.payload())),
            Ok(None) => Ok(None),
            Err(e) => Err(IpcError::Receive {
                name: self.name.clone(),
                why: format!("{e:?}"),
            }),
        }
    }
}
