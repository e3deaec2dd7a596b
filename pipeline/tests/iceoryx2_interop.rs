//! altifuse's `transport::service::Service` and a plain iceoryx2
//! `ipc::Service` (what the README's "attach your own consumer" reader may
//! well use, or any other binding) are the same services on the wire: each
//! receives, and is woken by, what the other publishes.

use altifuse_pipeline::config::IpcConfig;
use altifuse_pipeline::transport::{
    iceoryx2_config, service_name, Transport, WaitOutcome, Waiter, ESTIMATE,
};
use altifuse_pipeline::wire::HeightEstimate;
use iceoryx2::prelude::*;

fn namespace(dir: &tempfile::TempDir, tag: &str) -> IpcConfig {
    let id = format!("aftinterop{tag}{}", std::process::id());
    IpcConfig {
        prefix: id.clone(),
        iceoryx2_prefix: format!("{id}_"),
        iceoryx2_root: dir.path().join("iox2").to_string_lossy().into_owned(),
        ..IpcConfig::default()
    }
}

fn estimate(seq: u64) -> HeightEstimate {
    let mut e = HeightEstimate::default();
    e.header.seq = seq;
    e.height_m = seq as f64 * 0.25;
    e
}

/// A plain `ipc::Service` node in `ipc`'s namespace, and the estimate
/// service's two halves opened (not created) as a foreign consumer would.
fn plain(
    ipc: &IpcConfig,
) -> (
    Node<ipc::Service>,
    iceoryx2::service::port_factory::publish_subscribe::PortFactory<
        ipc::Service,
        HeightEstimate,
        (),
    >,
    iceoryx2::service::port_factory::event::PortFactory<ipc::Service>,
) {
    let cfg = iceoryx2_config(ipc).unwrap();
    let node = NodeBuilder::new()
        .config(&cfg)
        .signal_handling_mode(SignalHandlingMode::Disabled)
        .create::<ipc::Service>()
        .unwrap();
    let name: ServiceName = service_name(&ipc.prefix, ESTIMATE.suffix)
        .as_str()
        .try_into()
        .unwrap();
    let ps = node
        .service_builder(&name)
        .publish_subscribe::<HeightEstimate>()
        .open()
        .expect("a plain ipc::Service opens altifuse's service");
    let ev = node
        .service_builder(&name)
        .event()
        .open()
        .expect("a plain ipc::Service opens altifuse's event service");
    (node, ps, ev)
}

#[test]
fn a_plain_ipc_subscriber_receives_what_an_outlet_publishes() {
    let dir = tempfile::tempdir().unwrap();
    let ipc = namespace(&dir, "a");
    let t = Transport::new("interop-pub", &ipc).unwrap();
    let mut out = t.publisher(&ESTIMATE).unwrap();
    let (_node, ps, ev) = plain(&ipc);
    let listener = ev.listener_builder().create().unwrap();
    let subscriber = ps.subscriber_builder().create().unwrap();
    assert_eq!(out.subscribers(), 1);
    for seq in 0..50 {
        assert!(out.send(&estimate(seq)));
        let mut woken = 0;
        listener
            .timed_wait(|_| woken += 1, core::time::Duration::from_secs(1))
            .unwrap();
        assert!(woken >= 1, "no notification for sample {seq}");
        let s = subscriber.receive().unwrap().expect("sample queued");
        assert_eq!(*s.payload(), estimate(seq));
        assert!(subscriber.receive().unwrap().is_none());
    }
}

#[test]
fn an_inlet_receives_what_a_plain_ipc_publisher_sends() {
    let dir = tempfile::tempdir().unwrap();
    let ipc = namespace(&dir, "b");
    let t = Transport::new("interop-sub", &ipc).unwrap();
    let input = t.subscriber(&ESTIMATE).unwrap();
    let waiter = Waiter::new(&[input.fd()]).unwrap();
    let (_node, ps, ev) = plain(&ipc);
    let publisher = ps.publisher_builder().create().unwrap();
    let notifier = ev.notifier_builder().create().unwrap();
    assert_eq!(input.publishers(), 1);
    for seq in 0..50 {
        publisher.send_copy(estimate(seq)).unwrap();
        notifier.notify().unwrap();
        assert!(matches!(waiter.wait(1000), WaitOutcome::Ready(_)));
        input.clear_events();
        assert_eq!(input.receive(), Some(estimate(seq)));
        assert_eq!(input.receive(), None);
    }
}
