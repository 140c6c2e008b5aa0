//! iceoryx2 set-up shared by every process (feature `ipc`): one node builder and one opener of
//! a publish-subscribe service from its [`ServiceSpec`].
//!
//! [`node`] creates an `ipc::Service` node. It reads an iceoryx2 config file where iceoryx2
//! looks for one (`config/iceoryx2.toml` under the working directory,
//! `$HOME/.config/iceoryx2/iceoryx2.toml`, `/etc/iceoryx2/iceoryx2.toml`); without one it
//! uses iceoryx2's defaults explicitly, so iceoryx2 does not warn that no config file was
//! loaded. [`open_service`] opens or creates `<prefix>/<spec.name>` with the creator QoS of the
//! spec, so whichever process comes first creates the service identically. Failures are
//! [`IpcError`]s naming the node or service.

use crate::msg::ServiceSpec;
use core::fmt::Debug;
use iceoryx2::port::publisher::Publisher;
use iceoryx2::port::subscriber::Subscriber;
use iceoryx2::prelude::*;

/// The iceoryx2 service flavour of the system: inter-process shared memory, single-threaded
/// ports.
pub type Svc = ipc::Service;

/// Port factory of an open publish-subscribe service (keeps the service alive).
pub type Factory<T> = iceoryx2::service::port_factory::publish_subscribe::PortFactory<Svc, T, ()>;

/// What can cross iceoryx2 as a payload: the `Copy` types of [`crate::msg`].
pub trait Payload: Debug + ZeroCopySend + Copy + 'static {}

impl<T: Debug + ZeroCopySend + Copy + 'static> Payload for T {}

/// An iceoryx2 set-up failure.
#[derive(Clone, Debug, PartialEq, Eq, thiserror::Error)]
pub enum IpcError {
    /// The node name is not a valid iceoryx2 node name.
    #[error("iceoryx2 node name {name:?}: {why:?}")]
    NodeName {
        /// The name given.
        name: String,
        /// iceoryx2's reason.
        why: SemanticStringError,
    },
    /// The node could not be created.
    #[error("iceoryx2 node: {0}")]
    Node(#[from] iceoryx2::node::NodeCreationFailure),
    /// `<prefix>/<spec.name>` is not a valid service name.
    #[error("iceoryx2 service name {name:?}: {why:?}")]
    ServiceName {
        /// Full service name.
        name: String,
        /// iceoryx2's reason.
        why: iceoryx2::service::service_name::ServiceNameError,
    },
    /// The service could not be opened or created (e.g. another process created it with other
    /// QoS or another payload type).
    #[error("iceoryx2 service {name}: {why:?}")]
    Service {
        /// Full service name.
        name: String,
        /// iceoryx2's reason.
        why: iceoryx2::service::builder::publish_subscribe::PublishSubscribeOpenOrCreateError,
    },
    /// A publisher could not be created.
    #[error("iceoryx2 publisher on {name}: {why:?}")]
    Publisher {
        /// Full service name.
        name: String,
        /// iceoryx2's reason.
        why: iceoryx2::port::publisher::PublisherCreateError,
    },
    /// A subscriber could not be created.
    #[error("iceoryx2 subscriber on {name}: {why:?}")]
    Subscriber {
        /// Full service name.
        name: String,
        /// iceoryx2's reason.
        why: iceoryx2::port::subscriber::SubscriberCreateError,
    },
}

/// True if iceoryx2 would find a config file of its own (then it is used, as iceoryx2 does).
fn config_file_present() -> bool {
    let local = std::path::Path::new("config").join("iceoryx2.toml");
    let user = std::env::var_os("HOME").map(|h| {
        std::path::PathBuf::from(h)
            .join(".config")
            .join("iceoryx2")
            .join("iceoryx2.toml")
    });
    let global = std::path::Path::new("/etc/iceoryx2/iceoryx2.toml");
    local.is_file() || user.is_some_and(|u| u.is_file()) || global.is_file()
}

/// Creates this process's iceoryx2 node, named `name` (shown by `iox2 node list`) or unnamed.
pub fn node(name: Option<&str>) -> Result<Node<Svc>, IpcError> {
    let mut builder = NodeBuilder::new();
    if let Some(name) = name {
        let n = NodeName::new(name).map_err(|why| IpcError::NodeName {
            name: name.to_string(),
            why,
        })?;
        builder = builder.name(&n);
    }
    if !config_file_present() {
        builder = builder.config(&Config::default());
    }
    Ok(builder.create::<Svc>()?)
}

/// Full service name of `spec` under `prefix`, e.g. "lbrgrasp/controller/state".
pub fn service_name(prefix: &str, spec: &ServiceSpec) -> String {
    format!("{prefix}/{}", spec.name)
}

/// An open publish-subscribe service: its full name and port factory.
pub struct OpenService<T: Payload> {
    name: String,
    factory: Factory<T>,
}

impl<T: Payload> Debug for OpenService<T> {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        f.debug_struct("OpenService")
            .field("name", &self.name)
            .finish_non_exhaustive()
    }
}

impl<T: Payload> OpenService<T> {
    /// Full service name.
    pub fn name(&self) -> &str {
        &self.name
    }

    /// The port factory.
    pub fn factory(&self) -> &Factory<T> {
        &self.factory
    }

    /// A new publisher port.
    pub fn publisher(&self) -> Result<Publisher<Svc, T, ()>, IpcError> {
        self.factory
            .publisher_builder()
            .create()
            .map_err(|why| IpcError::Publisher {
                name: self.name.clone(),
                why,
            })
    }

    /// A new subscriber port.
    pub fn subscriber(&self) -> Result<Subscriber<Svc, T, ()>, IpcError> {
        self.factory
            .subscriber_builder()
            .create()
            .map_err(|why| IpcError::Subscriber {
                name: self.name.clone(),
                why,
            })
    }

    /// The full name and the port factory.
    pub fn into_parts(self) -> (String, Factory<T>) {
        (self.name, self.factory)
    }
}

/// Opens (or creates) the publish-subscribe service `spec` under `prefix` with the spec's
/// creator QoS.
pub fn open_service<T: Payload>(
    node: &Node<Svc>,
    prefix: &str,
    spec: &ServiceSpec,
) -> Result<OpenService<T>, IpcError> {
    let name = service_name(prefix, spec);
    let sn = ServiceName::new(&name).map_err(|why| IpcError::ServiceName {
        name: name.clone(),
        why,
    })?;
    let factory = node
        .service_builder(&sn)
        .publish_subscribe::<T>()
        .history_size(spec.history_size)
        .subscriber_max_buffer_size(spec.subscriber_max_buffer_size)
        .max_publishers(spec.max_publishers)
        .max_subscribers(spec.max_subscribers)
        .enable_safe_overflow(spec.safe_overflow)
        .open_or_create()
        .map_err(|why| IpcError::Service {
            name: name.clone(),
            why,
        })?;
    Ok(OpenService { name, factory })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::msg::{ControllerState, SERVICE_CONTROLLER_STATE};

    #[test]
    fn a_service_opened_twice_connects_its_ports() {
        let prefix = format!("shared-ipc-test-{}", std::process::id());
        let node = node(Some("shared-ipc-test")).unwrap();
        let a = open_service::<ControllerState>(&node, &prefix, &SERVICE_CONTROLLER_STATE).unwrap();
        let b = open_service::<ControllerState>(&node, &prefix, &SERVICE_CONTROLLER_STATE).unwrap();
        assert_eq!(a.name(), format!("{prefix}/controller/state"));
        let publisher = a.publisher().unwrap();
        let subscriber = b.subscriber().unwrap();
        let state = ControllerState {
            cycles: 7,
            ..ControllerState::default()
        };
        assert_eq!(publisher.send_copy(state).unwrap(), 1);
        let got = subscriber.receive().unwrap().map(|s| *s.payload());
        assert_eq!(got.map(|s| s.cycles), Some(7));
    }

    #[test]
    fn bad_names_are_typed_errors() {
        let node = node(None).unwrap();
        let long = "x".repeat(4096);
        let r = open_service::<ControllerState>(&node, &long, &SERVICE_CONTROLLER_STATE);
        assert!(matches!(r, Err(IpcError::ServiceName { .. })), "{r:?}");
        assert!(matches!(
            super::node(Some(&long)),
            Err(IpcError::NodeName { .. })
        ));
    }
}
