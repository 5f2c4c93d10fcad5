//! Typed iceoryx2 ports. Every output is one publish-subscribe service named
//! `<graph>/<node>/<output>`; every node owns one event service `<graph>/<node>/_wake` that its
//! producers notify after each send, so a node sleeps until it has work.

use std::time::Duration;

use iceoryx2::port::listener::Listener;
use iceoryx2::port::notifier::Notifier;
use iceoryx2::port::publisher::Publisher;
use iceoryx2::port::subscriber::Subscriber;
use iceoryx2::port::update_connections::UpdateConnections;
use iceoryx2::prelude::*;
use iceoryx2::sample::Sample;
use iceoryx2::sample_mut::SampleMut;
use nighthawk_messages::{FrameHeader, Message, WireMessage, MAX_FRAME_BYTES};

use crate::error::TransportError;
use crate::graph::QueuePolicy;

pub type IpcNode = iceoryx2::node::Node<ipc::Service>;

/// Event ids on a node's wake service.
pub const WAKE_DATA: EventId = EventId::new(0);
pub(crate) const WAKE_STOP: EventId = EventId::new(1);
pub(crate) const WAKE_GO: EventId = EventId::new(2);
pub(crate) const WAKE_CONNECT: EventId = EventId::new(3);
/// Event ids on the launcher's control service; READY and CONNECTED are offset by the node's index.
pub(crate) const CONTROL_STOP_REQUEST: EventId = EventId::new(1);
pub(crate) const CONTROL_READY_BASE: usize = 1000;
pub(crate) const CONTROL_CONNECTED_BASE: usize = 4096;
/// The most nodes one graph may have: every node needs its own READY and CONNECTED event id.
pub const MAX_NODES: usize = CONTROL_CONNECTED_BASE - CONTROL_READY_BASE;
const EVENT_ID_MAX: usize = 8191;
/// Monitors, benchmarks and tests may attach beside the graph's own consumers.
const SPARE_SUBSCRIBERS: usize = 4;

/// Settings both ends of one output's service must agree on; derived from the graph alone, so
/// every process computes the same.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct ServiceSettings {
    pub policy: QueuePolicy,
    pub max_depth: usize,
    pub consumers: usize,
}

/// Carries the launcher's process id to the node processes it starts.
pub(crate) const LAUNCHER_PID_ENV: &str = "NIGHTHAWK_LAUNCHER_PID";

/// The launch this process belongs to: the launcher's process id (its own, or the one its
/// launcher handed down).
pub(crate) fn launch_id() -> u32 {
    std::env::var(LAUNCHER_PID_ENV)
        .ok()
        .and_then(|pid| pid.parse().ok())
        .unwrap_or_else(std::process::id)
}

/// One launch of a graph: its name and the launcher's process id. Two launches of the same
/// graph on one machine (an experiment and a test beside it, two tests at once) would otherwise
/// share their services and tear each other down.
pub fn graph_instance(graph: &str) -> String {
    format!("{graph}/{}", launch_id())
}

pub fn output_service_name(graph: &str, node: &str, output: &str) -> String {
    format!("{}/{node}/{output}", graph_instance(graph))
}

pub fn wake_service_name(graph: &str, node: &str) -> String {
    format!("{}/{node}/_wake", graph_instance(graph))
}

pub fn control_service_name(graph: &str) -> String {
    format!("{}/_control", graph_instance(graph))
}

fn service_name(name: &str) -> Result<ServiceName, TransportError> {
    ServiceName::new(name).map_err(|error| TransportError::Service {
        service: name.to_owned(),
        reason: format!("invalid service name: {error:?}"),
    })
}

pub fn create_node(name: &str) -> Result<IpcNode, TransportError> {
    let node_name = NodeName::new(name).map_err(TransportError::node(name))?;
    NodeBuilder::new()
        .name(&node_name)
        // Signals are the launcher's business: it stops nodes in order.
        .signal_handling_mode(SignalHandlingMode::Disabled)
        .create::<ipc::Service>()
        .map_err(TransportError::node(name))
}

type EventFactory = iceoryx2::service::port_factory::event::PortFactory<ipc::Service>;

fn event_service(node: &IpcNode, name: &str) -> Result<EventFactory, TransportError> {
    node.service_builder(&service_name(name)?)
        .event()
        .event_id_max_value(EVENT_ID_MAX)
        .max_notifiers(64)
        .max_listeners(4)
        .max_nodes(64)
        .open_or_create()
        .map_err(TransportError::service(name))
}

/// Wakes another node (or the launcher).
pub struct Waker {
    notifier: Notifier<ipc::Service>,
    service: String,
}

impl Waker {
    pub fn open(node: &IpcNode, service: &str) -> Result<Self, TransportError> {
        let notifier = event_service(node, service)?
            .notifier_builder()
            .create()
            .map_err(TransportError::port(service))?;
        Ok(Self {
            notifier,
            service: service.to_owned(),
        })
    }

    pub fn notify(&self, id: EventId) -> Result<(), TransportError> {
        self.notifier
            .notify_with_custom_event_id(id)
            .map(drop)
            .map_err(TransportError::send(&self.service))
    }
}

/// The shortest wait handed to iceoryx2: its socket timeout's resolution.
const MIN_TIMED_WAIT: Duration = Duration::from_micros(1);

/// A node's own wake listener.
pub struct WakeListener {
    listener: Listener<ipc::Service>,
    service: String,
}

impl WakeListener {
    pub fn open(node: &IpcNode, service: &str) -> Result<Self, TransportError> {
        let listener = event_service(node, service)?
            .listener_builder()
            .create()
            .map_err(TransportError::port(service))?;
        Ok(Self {
            listener,
            service: service.to_owned(),
        })
    }

    /// Waits up to `timeout` (zero: just polls) and returns the event ids that arrived.
    pub fn wait(
        &self,
        timeout: Duration,
        mut on_id: impl FnMut(EventId),
    ) -> Result<(), TransportError> {
        let result = if timeout.is_zero() {
            self.listener.try_wait(|activation| on_id(activation.id))
        } else {
            // iceoryx2 waits on a socket with SO_RCVTIMEO in whole microseconds, and a timeout
            // that truncates to zero there means *no* timeout: a timer due in 0.4 µs would block
            // the node until the next event (a robot relay without one stood still for 30 s).
            self.listener.timed_wait(
                |activation| on_id(activation.id),
                timeout.max(MIN_TIMED_WAIT),
            )
        };
        match result {
            // A signal interrupted the wait; the caller looks at its stop flag next.
            Ok(_) | Err(iceoryx2::port::listener::ListenerWaitError::InterruptSignal) => Ok(()),
            Err(error) => Err(TransportError::Wait {
                node: self.service.clone(),
                reason: format!("{error:?}"),
            }),
        }
    }
}

fn open_consumer_wakers(
    node: &IpcNode,
    consumers: &[String],
) -> Result<Vec<Waker>, TransportError> {
    consumers
        .iter()
        .map(|service| Waker::open(node, service))
        .collect()
}

fn notify_all(wakers: &[Waker]) -> Result<(), TransportError> {
    wakers.iter().try_for_each(|waker| waker.notify(WAKE_DATA))
}

fn backpressure(policy: QueuePolicy) -> BackpressureStrategy {
    match policy {
        QueuePolicy::Latest => BackpressureStrategy::DiscardData,
        QueuePolicy::Lossless => BackpressureStrategy::RetryUntilDelivered,
    }
}

macro_rules! configure_service {
    ($builder:expr, $settings:expr) => {
        $builder
            .enable_safe_overflow($settings.policy == QueuePolicy::Latest)
            .subscriber_max_buffer_size($settings.max_depth.max(1))
            .subscriber_max_borrowed_samples(2)
            .history_size(0)
            .max_subscribers($settings.consumers + SPARE_SUBSCRIBERS)
            .max_publishers(2)
            .max_nodes($settings.consumers + SPARE_SUBSCRIBERS + 2)
    };
}

type FrameService = iceoryx2::service::port_factory::publish_subscribe::PortFactory<
    ipc::Service,
    [u8],
    FrameHeader,
>;
type MessageService<T> =
    iceoryx2::service::port_factory::publish_subscribe::PortFactory<ipc::Service, T, ()>;

fn frame_service(
    node: &IpcNode,
    name: &str,
    settings: ServiceSettings,
) -> Result<FrameService, TransportError> {
    configure_service!(
        node.service_builder(&service_name(name)?)
            .publish_subscribe::<[u8]>()
            .user_header::<FrameHeader>(),
        settings
    )
    .open_or_create()
    .map_err(|error| TransportError::Service {
        service: name.to_owned(),
        reason: format!(
            "{error:?} (a stale service from a crashed run? `nighthawk clean` removes it)"
        ),
    })
}

fn message_service<T: WireMessage>(
    node: &IpcNode,
    name: &str,
    settings: ServiceSettings,
) -> Result<MessageService<T>, TransportError> {
    configure_service!(
        node.service_builder(&service_name(name)?)
            .publish_subscribe::<T>(),
        settings
    )
    .open_or_create()
    .map_err(|error| TransportError::Service {
        service: name.to_owned(),
        reason: format!(
            "{error:?} (a stale service from a crashed run? `nighthawk clean` removes it)"
        ),
    })
}

/// Publishes frames written in place into shared memory.
pub struct FrameOutput {
    publisher: Publisher<ipc::Service, [u8], FrameHeader>,
    wakers: Vec<Waker>,
    service: String,
}

/// A frame being written in shared memory; nothing is copied when it is sent.
pub struct FrameLoan<'a> {
    sample: SampleMut<ipc::Service, [u8], FrameHeader>,
    output: &'a FrameOutput,
}

impl FrameLoan<'_> {
    pub fn header_mut(&mut self) -> &mut FrameHeader {
        self.sample.user_header_mut()
    }

    pub fn pixels_mut(&mut self) -> &mut [u8] {
        self.sample.payload_mut()
    }

    pub fn send(self) -> Result<(), TransportError> {
        let output = self.output;
        self.sample
            .send()
            .map_err(TransportError::send(&output.service))?;
        notify_all(&output.wakers)
    }
}

impl FrameOutput {
    pub fn open(
        node: &IpcNode,
        service: &str,
        settings: ServiceSettings,
        consumer_wakes: &[String],
    ) -> Result<Self, TransportError> {
        let publisher = frame_service(node, service, settings)?
            .publisher_builder()
            // Start at VGA and grow in powers of two: a Full-HD RGB camera does not cost every
            // small stream its memory.
            .initial_max_slice_len(640 * 480)
            .allocation_strategy(AllocationStrategy::PowerOfTwo)
            .max_loaned_samples(2)
            .backpressure_strategy(backpressure(settings.policy))
            .create()
            .map_err(TransportError::port(service))?;
        Ok(Self {
            publisher,
            wakers: open_consumer_wakers(node, consumer_wakes)?,
            service: service.to_owned(),
        })
    }

    /// Loans a zeroed frame sized for `header` (`stride_bytes × height` bytes).
    pub fn loan(&self, header: FrameHeader) -> Result<FrameLoan<'_>, TransportError> {
        let bytes = header.payload_len().ok_or_else(|| TransportError::Send {
            service: self.service.clone(),
            reason: format!(
                "frame header has an unknown pixel format code {}",
                header.pixel_format
            ),
        })?;
        if bytes > MAX_FRAME_BYTES {
            return Err(TransportError::FrameTooLarge {
                service: self.service.clone(),
                bytes,
                max: MAX_FRAME_BYTES,
            });
        }
        let mut sample =
            self.publisher
                .loan_slice(bytes)
                .map_err(|error| TransportError::Send {
                    service: self.service.clone(),
                    reason: format!("cannot loan {bytes} bytes: {error:?}"),
                })?;
        *sample.user_header_mut() = header;
        Ok(FrameLoan {
            sample,
            output: self,
        })
    }

    pub fn service(&self) -> &str {
        &self.service
    }
}

/// Publishes fixed-size messages.
pub struct Output<T: WireMessage> {
    publisher: Publisher<ipc::Service, T, ()>,
    wakers: Vec<Waker>,
    service: String,
}

impl<T: WireMessage> Output<T> {
    pub fn open(
        node: &IpcNode,
        service: &str,
        settings: ServiceSettings,
        consumer_wakes: &[String],
    ) -> Result<Self, TransportError> {
        let publisher = message_service::<T>(node, service, settings)?
            .publisher_builder()
            .max_loaned_samples(2)
            .backpressure_strategy(backpressure(settings.policy))
            .create()
            .map_err(TransportError::port(service))?;
        Ok(Self {
            publisher,
            wakers: open_consumer_wakers(node, consumer_wakes)?,
            service: service.to_owned(),
        })
    }

    pub fn send(&self, message: T) -> Result<(), TransportError> {
        self.publisher
            .send_copy(message)
            .map_err(TransportError::send(&self.service))?;
        notify_all(&self.wakers)
    }
}

pub type FrameSample = Sample<ipc::Service, [u8], FrameHeader>;

/// Receives frames; the sample stays in shared memory until dropped.
pub struct FrameInput {
    subscriber: Subscriber<ipc::Service, [u8], FrameHeader>,
    service: String,
}

impl FrameInput {
    pub fn open(
        node: &IpcNode,
        service: &str,
        settings: ServiceSettings,
        depth: usize,
    ) -> Result<Self, TransportError> {
        let subscriber = frame_service(node, service, settings)?
            .subscriber_builder()
            .buffer_size(depth.max(1))
            .create()
            .map_err(TransportError::port(service))?;
        Ok(Self {
            subscriber,
            service: service.to_owned(),
        })
    }

    /// Attaches to every publisher that exists now. A publisher whose subscriber has not attached
    /// yet drops samples once the queue is full, even on a lossless edge, so the start-up barrier
    /// connects every input before anyone sends.
    pub fn connect(&self) -> Result<(), TransportError> {
        connect_subscriber(&self.subscriber, &self.service)
    }

    pub fn receive(&self) -> Result<Option<FrameSample>, TransportError> {
        self.subscriber
            .receive()
            .map_err(TransportError::receive(&self.service))
    }
}

/// A typed message input behind one interface, whatever its message type.
pub trait MessageInput {
    fn receive(&self) -> Result<Option<Message>, TransportError>;
    /// See [`FrameInput::connect`].
    fn connect(&self) -> Result<(), TransportError>;
}

fn connect_subscriber(
    subscriber: &impl UpdateConnections,
    service: &str,
) -> Result<(), TransportError> {
    subscriber
        .update_connections()
        .map_err(|error| TransportError::Port {
            service: service.to_owned(),
            reason: format!("cannot connect to its publishers: {error:?}"),
        })
}

pub struct TypedInput<T: WireMessage> {
    subscriber: Subscriber<ipc::Service, T, ()>,
    service: String,
}

impl<T: WireMessage> TypedInput<T> {
    pub fn open(
        node: &IpcNode,
        service: &str,
        settings: ServiceSettings,
        depth: usize,
    ) -> Result<Self, TransportError> {
        let subscriber = message_service::<T>(node, service, settings)?
            .subscriber_builder()
            .buffer_size(depth.max(1))
            .create()
            .map_err(TransportError::port(service))?;
        Ok(Self {
            subscriber,
            service: service.to_owned(),
        })
    }

    pub fn receive_typed(&self) -> Result<Option<T>, TransportError> {
        self.subscriber
            .receive()
            .map(|sample| sample.map(|sample| *sample.payload()))
            .map_err(TransportError::receive(&self.service))
    }
}

impl<T: WireMessage> MessageInput for TypedInput<T> {
    fn receive(&self) -> Result<Option<Message>, TransportError> {
        Ok(self.receive_typed()?.map(WireMessage::into_message))
    }

    fn connect(&self) -> Result<(), TransportError> {
        connect_subscriber(&self.subscriber, &self.service)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use nighthawk_messages::PixelFormat;

    fn mono8_header(seq: u64) -> FrameHeader {
        FrameHeader {
            seq,
            width: 4,
            height: 2,
            stride_bytes: 4,
            pixel_format: PixelFormat::Mono8 as u32,
            ..FrameHeader::default()
        }
    }

    /// A wait shorter than a microsecond ends like any other timed wait, with no event to end it.
    #[test]
    fn a_sub_microsecond_wait_returns_without_an_event() {
        let node =
            create_node(&format!("nighthawk-test-wait-{}", std::process::id())).expect("node");
        let service = format!("nighthawk-test/{}/wait", std::process::id());
        let listener = WakeListener::open(&node, &service).expect("listener");
        let (done_tx, done_rx) = std::sync::mpsc::channel::<()>();
        std::thread::scope(|scope| {
            // A watchdog ends a wait that blocked, so that the test fails instead of hanging.
            let service = service.as_str();
            let watchdog = scope.spawn(move || {
                if done_rx.recv_timeout(Duration::from_secs(10)).is_ok() {
                    return false;
                }
                let node = create_node(&format!("nighthawk-test-dog-{}", std::process::id()))
                    .expect("node");
                let waker = Waker::open(&node, service).expect("waker");
                while done_rx.recv_timeout(Duration::from_millis(100)).is_err() {
                    waker.notify(EventId::new(0)).expect("notify");
                }
                true
            });
            for nanos in [1, 400, 999] {
                listener
                    .wait(Duration::from_nanos(nanos), |_| {})
                    .expect("wait");
            }
            done_tx.send(()).expect("done");
            let woken = watchdog.join().expect("watchdog");
            assert!(!woken, "a 1-999 ns wait blocked until an event came");
        });
    }

    /// A publisher that fills the queue before its subscriber first receives must wait, not drop:
    /// the start-up barrier's CONNECT step exists for this.
    #[test]
    fn a_connected_lossless_input_loses_nothing_sent_before_its_first_receive() {
        let service = format!("nighthawk-test/{}/connect", std::process::id());
        let depth = 2;
        let settings = ServiceSettings {
            policy: QueuePolicy::Lossless,
            max_depth: depth,
            consumers: 1,
        };
        let node = create_node(&format!("nighthawk-test-rx-{}", std::process::id())).expect("node");
        let input = FrameInput::open(&node, &service, settings, depth).expect("input");

        let frames = depth as u64 + 3;
        let (created_tx, created_rx) = std::sync::mpsc::channel();
        let (connected_tx, connected_rx) = std::sync::mpsc::channel();
        std::thread::scope(|scope| {
            let service = service.as_str();
            scope.spawn(move || {
                let node = create_node(&format!("nighthawk-test-tx-{}", std::process::id()))
                    .expect("node");
                let output = FrameOutput::open(&node, service, settings, &[]).expect("output");
                created_tx.send(()).expect("created");
                connected_rx.recv().expect("connected");
                for seq in 0..frames {
                    output
                        .loan(mono8_header(seq))
                        .expect("loan")
                        .send()
                        .expect("send");
                }
            });
            created_rx.recv().expect("publisher created");
            input.connect().expect("connect");
            connected_tx.send(()).expect("go");
            // Let the publisher run into the full queue before anything is received.
            std::thread::sleep(Duration::from_millis(200));
            let mut received = Vec::new();
            let deadline = std::time::Instant::now() + Duration::from_secs(5);
            while received.len() < frames as usize && std::time::Instant::now() < deadline {
                if let Some(sample) = input.receive().expect("receive") {
                    received.push(sample.user_header().seq);
                }
            }
            assert_eq!(received, (0..frames).collect::<Vec<_>>());
        });
    }
}
