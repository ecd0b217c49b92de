//! The bus's error: what failed, on which service, and iceoryx2's reason.

/// A bus operation that failed.
#[derive(Debug, thiserror::Error)]
pub enum BusError {
    /// The instance name is not usable in a service name.
    #[error("invalid instance name {0:?}: use 1 to 64 of A-Z a-z 0-9 _ - .")]
    Instance(String),
    /// The iceoryx2 node could not be created.
    #[error("cannot create the iceoryx2 node {name:?}: {detail}")]
    Node {
        /// Node name.
        name: String,
        /// iceoryx2's reason.
        detail: String,
    },
    /// A service could not be opened or created (for example with other QoS or another payload type: a
    /// client built against a different payload layout gets `IncompatibleTypes`).
    #[error("cannot open the service {service}: {detail}")]
    Service {
        /// Service name.
        service: String,
        /// iceoryx2's reason.
        detail: String,
    },
    /// The service's only publisher slot is taken: another process publishes on this instance, or one that
    /// crashed has not been cleaned up yet (cleanup runs when the next node is created).
    #[error(
        "{service} already has a publisher: another process publishes on this instance (use another \
         --instance), or a crashed one is not cleaned up yet (retry)"
    )]
    PublisherTaken {
        /// Service name.
        service: String,
    },
    /// A port could not be created.
    #[error("cannot create a {port} on {service}: {detail}")]
    Port {
        /// Service name.
        service: String,
        /// Which port.
        port: &'static str,
        /// iceoryx2's reason.
        detail: String,
    },
    /// A message could not be sent or received.
    #[error("cannot {action} on {service}: {detail}")]
    Transfer {
        /// Service name.
        service: String,
        /// `send`, `receive`, `notify`, `wait`.
        action: &'static str,
        /// iceoryx2's reason.
        detail: String,
    },
}

/// iceoryx2's errors as text (their `Debug` names the variant, e.g. `IncompatibleTypes`).
pub(crate) fn detail(e: impl core::fmt::Debug) -> String {
    format!("{e:?}")
}
