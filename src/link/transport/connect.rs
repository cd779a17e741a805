//! Opening a link: the connection strings (`udpin:`, `udpout:`, `tcpin:`, `tcpout:`,
//! `serial:PORT:BAUD`), UDP on our own socket, TCP and serial on the crate's
//! connections within the connect timeout, and a link from a socket a test bound.

use std::io;
use std::sync::atomic::AtomicU8;

use mavlink::{AsyncConnectable, AsyncMavConnection, ConnectionAddress, MavlinkVersion, TcpConfig};

use super::link::Conn;
use super::signing::Signing;
use super::{Link, LinkError, LinkOptions, TransportKind};
use crate::link::MavMessage;
use crate::link::udp::UdpConn;
use crate::link::vocab::COMPANION_COMPONENT_ID;

/// The transport a connection string names, by its scheme (`None`: not one we know).
pub(super) fn kind_of(address: &str) -> Option<TransportKind> {
    let (scheme, _) = address.split_once(':')?;
    match scheme {
        "udpin" | "udpout" => Some(TransportKind::Udp),
        "tcpin" | "tcpout" => Some(TransportKind::Tcp),
        "serial" => Some(TransportKind::Serial),
        _ => None,
    }
}

impl Link {
    /// Open `address` (see the module doc for the forms).
    ///
    /// # Errors
    /// [`LinkError::BadAddress`], [`LinkError::Connect`] or
    /// [`LinkError::ConnectTimeout`].
    pub async fn connect(address: &str, options: LinkOptions) -> Result<Self, LinkError> {
        let bad = |reason: String| LinkError::BadAddress {
            address: address.to_owned(),
            reason,
        };
        let kind = kind_of(address).ok_or_else(|| bad("unknown scheme".to_owned()))?;
        if kind == TransportKind::Udp {
            let (scheme, host_port) = address.split_once(':').unwrap_or((address, ""));
            let conn = UdpConn::open(scheme == "udpin", host_port)
                .await
                .map_err(|source| match source.kind() {
                    io::ErrorKind::InvalidInput => bad(source.to_string()),
                    _ => LinkError::Connect {
                        address: address.to_owned(),
                        source,
                    },
                })?;
            return Ok(Self::new(Conn::Udp(conn), kind, options, address));
        }
        let parsed = ConnectionAddress::parse_address(address).map_err(|e| bad(e.to_string()))?;
        Self::open(address, kind, parsed, options).await
    }

    /// A link on an already bound UDP socket: `inbound` = `udpin` semantics (reply to
    /// whoever spoke last), else `udpout` (the socket must be connected to its peer).
    /// Tests bind `127.0.0.1:0` and hand the socket over: no fixed ports.
    ///
    /// # Errors
    /// [`LinkError::Connect`].
    pub async fn from_udp_socket(
        socket: std::net::UdpSocket,
        inbound: bool,
        options: LinkOptions,
    ) -> Result<Self, LinkError> {
        let label = socket
            .local_addr()
            .map(|a| format!("udp socket {a}"))
            .unwrap_or_else(|_| "udp socket".to_owned());
        let conn = UdpConn::from_std(socket, inbound).map_err(|source| LinkError::Connect {
            address: label.clone(),
            source,
        })?;
        Ok(Self::new(
            Conn::Udp(conn),
            TransportKind::Udp,
            options,
            &label,
        ))
    }

    /// A `tcpin` link on an already bound listener: waits (at most the connect
    /// timeout) for one peer to connect. Tests bind `127.0.0.1:0`: no fixed ports.
    ///
    /// # Errors
    /// [`LinkError::Connect`] or [`LinkError::ConnectTimeout`].
    pub async fn from_tcp_listener(
        listener: std::net::TcpListener,
        options: LinkOptions,
    ) -> Result<Self, LinkError> {
        let label = listener
            .local_addr()
            .map(|a| format!("tcpin:{a}"))
            .unwrap_or_else(|_| "tcp listener".to_owned());
        let config = TcpConfig::from_listener(listener).map_err(|source| LinkError::Connect {
            address: label.clone(),
            source,
        })?;
        Self::open(&label, TransportKind::Tcp, config.into(), options).await
    }

    async fn open(
        label: &str,
        kind: TransportKind,
        address: ConnectionAddress,
        options: LinkOptions,
    ) -> Result<Self, LinkError> {
        let timeout_ms = u64::try_from(options.connect_timeout.as_millis()).unwrap_or(u64::MAX);
        let opened = tokio::time::timeout(
            options.connect_timeout,
            address.connect_async::<MavMessage>(),
        )
        .await
        .map_err(|_| LinkError::ConnectTimeout {
            address: label.to_owned(),
            timeout_ms,
        })?;
        let mut conn = opened.map_err(|source| LinkError::Connect {
            address: label.to_owned(),
            source,
        })?;
        conn.set_protocol_version(MavlinkVersion::V2);
        conn.set_allow_recv_any_version(true);
        conn.setup_signing(
            options
                .signing
                .as_ref()
                .map(|k| k.config(options.signing_link_id)),
        );
        Ok(Self::new(Conn::Stream(conn), kind, options, label))
    }

    fn new(conn: Conn, kind: TransportKind, options: LinkOptions, address: &str) -> Self {
        // A companion's `udpin` answers only the vehicle: its address is the one its
        // autopilot's HEARTBEAT comes from (see `udp`).
        let conn = match conn {
            Conn::Udp(u) if options.identity.component_id == COMPANION_COMPONENT_ID => {
                Conn::Udp(u.pinned_to_vehicle(options.identity.system_id))
            }
            other => other,
        };
        let signing = options
            .signing
            .as_ref()
            .map(|k| Signing::new(k, options.signing_link_id));
        Self {
            conn,
            kind,
            options,
            signing,
            sequence: AtomicU8::new(0),
            address: address.to_owned(),
        }
    }
}
