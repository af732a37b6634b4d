//! What the protocol's zenoh tests share.

/// A zenoh endpoint on a loopback TCP port that was free a moment ago.
pub fn loopback_endpoint() -> String {
    let port = std::net::TcpListener::bind("127.0.0.1:0")
        .unwrap()
        .local_addr()
        .unwrap()
        .port();
    format!("tcp/127.0.0.1:{port}")
}
