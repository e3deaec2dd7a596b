//! The iceoryx2 service type of every altifuse process: `ipc::Service` in
//! every associated type — same shared-memory layout, same files, same
//! event mechanism, so a plain `ipc::Service` process (yours, or any other
//! iceoryx2 binding) interoperates with the daemon — except the
//! process-local `ArcThreadSafetyPolicy`, which is [`Pooled`] instead of an
//! `Rc`: iceoryx2 0.10.0 creates one per loaned sample, and a pooled block is
//! reused instead of allocated. Like `ipc::Service`, its ports and samples
//! stay on the thread that created them (neither `Send` nor `Sync`).

use core::fmt::Debug;

use iceoryx2::prelude::ipc;
use iceoryx2::service::Service as IoxService;
use iceoryx2_bb_elementary_traits::testing::abandonable::Abandonable;
use iceoryx2_bb_elementary_traits::zero_copy_send::ZeroCopySend;

use super::pool::Pooled;

type Ipc = ipc::Service;

/// `ipc::Service` with pooled per-sample state (see the module doc).
#[derive(Debug, Clone)]
pub struct Service {}

impl IoxService for Service {
    type StaticStorage = <Ipc as IoxService>::StaticStorage;
    type ConfigSerializer = <Ipc as IoxService>::ConfigSerializer;
    type PersistentDynamicStorage<T: Debug + Send + Sync + ZeroCopySend + 'static> =
        <Ipc as IoxService>::PersistentDynamicStorage<T>;
    type Bag = <Ipc as IoxService>::Bag;
    type DynamicStorage<T: Debug + Send + Sync + ZeroCopySend + 'static> =
        <Ipc as IoxService>::DynamicStorage<T>;
    type ServiceNameHasher = <Ipc as IoxService>::ServiceNameHasher;
    type SharedMemory = <Ipc as IoxService>::SharedMemory;
    type ResizableSharedMemory = <Ipc as IoxService>::ResizableSharedMemory;
    type Connection = <Ipc as IoxService>::Connection;
    type Event = <Ipc as IoxService>::Event;
    type Monitoring = <Ipc as IoxService>::Monitoring;
    type Reactor = <Ipc as IoxService>::Reactor;
    type ArcThreadSafetyPolicy<T: Send + Debug + Abandonable> = Pooled<T>;
    type BlackboardMgmt<KeyType: Send + Sync + Debug + ZeroCopySend + 'static> =
        <Ipc as IoxService>::BlackboardMgmt<KeyType>;
    type BlackboardPayload = <Ipc as IoxService>::BlackboardPayload;
    type UniqueId = <Ipc as IoxService>::UniqueId;
}

impl iceoryx2::service::internal::ServiceInternal<Service> for Service {}

#[cfg(test)]
mod tests {
    use core::marker::PhantomData;

    use iceoryx2::port::publisher::Publisher;
    use iceoryx2::port::subscriber::Subscriber;
    use iceoryx2::prelude::{ipc, Node};

    use super::super::pool::tests::{SendProbe, ViaAny, ViaSend};

    #[test]
    // the `&&` selects the method (see SendProbe)
    #[allow(clippy::needless_borrow)]
    fn ports_and_nodes_are_send_exactly_as_with_ipc_service() {
        type P<S> = Publisher<S, u64, ()>;
        type Sub<S> = Subscriber<S, u64, ()>;
        assert!(!(&&SendProbe::<P<ipc::Service>>(PhantomData)).is_send());
        assert!(!(&&SendProbe::<P<super::Service>>(PhantomData)).is_send());
        assert!(!(&&SendProbe::<Sub<ipc::Service>>(PhantomData)).is_send());
        assert!(!(&&SendProbe::<Sub<super::Service>>(PhantomData)).is_send());
        assert!((&&SendProbe::<Node<ipc::Service>>(PhantomData)).is_send());
        assert!((&&SendProbe::<Node<super::Service>>(PhantomData)).is_send());
    }
}
