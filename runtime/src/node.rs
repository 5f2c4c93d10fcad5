//! The node engine: a node's ports, its operator, and the event loop that feeds one to the
//! other.

use std::collections::HashMap;
use std::panic::{catch_unwind, AssertUnwindSafe};
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;
use std::time::{Duration, Instant};

use nighthawk_messages::*;
use tracing::{debug, error, info, info_span, warn};

use crate::api::{Context, DynOperator, Event, Frame, InputData, OutputPort};
use crate::error::{NodeFailure, OperatorError, TransportError};
use crate::graph::{Graph, NodeSpec, QueuePolicy, RestartPolicy, WaitMode};
use crate::ports::{
    control_service_name, create_node, graph_instance, output_service_name, wake_service_name,
    FrameInput, FrameOutput, IpcNode, MessageInput, Output, ServiceSettings, TypedInput,
    WakeListener, Waker, CONTROL_CONNECTED_BASE, CONTROL_READY_BASE, CONTROL_STOP_REQUEST,
    WAKE_CONNECT, WAKE_GO, WAKE_STOP,
};
use crate::registry::{OperatorInfo, Registry};
use crate::validate::effective_queue;

/// Longest a node sleeps without looking at its stop flag (signals do not wake the listener).
const STOP_POLL: Duration = Duration::from_millis(50);
/// Restarts allowed for a `restart: on-failure` node before its failure stops the graph.
pub const MAX_RESTARTS: u32 = 3;

macro_rules! port_openers {
    ($($kind:ident),*) => {
        fn open_output(
            node: &IpcNode,
            kind: MessageKind,
            service: &str,
            settings: ServiceSettings,
            wakes: &[String],
        ) -> Result<OutputPort, TransportError> {
            Ok(match kind {
                MessageKind::Frame => OutputPort::Frame(FrameOutput::open(node, service, settings, wakes)?),
                $(MessageKind::$kind => OutputPort::$kind(Output::<$kind>::open(node, service, settings, wakes)?),)*
            })
        }

        fn open_message_input(
            node: &IpcNode,
            kind: MessageKind,
            service: &str,
            settings: ServiceSettings,
            depth: usize,
        ) -> Result<Box<dyn MessageInput>, TransportError> {
            Ok(match kind {
                MessageKind::Frame => unreachable!("frame inputs are opened as FrameInput"),
                $(MessageKind::$kind => Box::new(TypedInput::<$kind>::open(node, service, settings, depth)?),)*
            })
        }
    };
}

nighthawk_messages::for_each_message!(port_openers);

enum InputPort {
    Frame(FrameInput),
    Message(Box<dyn MessageInput>),
}

struct BoundInput {
    name: String,
    policy: QueuePolicy,
    port: InputPort,
    /// Samples a `latest` input skipped because a newer one was already waiting.
    superseded: u64,
    malformed: u64,
}

/// Settings of the service behind `producer/output`, computed from the graph alone.
pub fn service_settings(
    graph: &Graph,
    registry: &Registry,
    producer: &str,
    output: &str,
) -> Option<(MessageKind, ServiceSettings)> {
    let kind = registry
        .get(&graph.node(producer)?.operator)?
        .output(output)?
        .kind;
    let mut policy = None;
    let mut max_depth = 1;
    let mut consumers = 0;
    for (_, input) in graph.consumers_of(producer, output) {
        let (input_policy, depth) = effective_queue(input, kind);
        policy = Some(input_policy);
        max_depth = max_depth.max(depth);
        consumers += 1;
    }
    let policy = policy.unwrap_or(match kind {
        MessageKind::Frame => QueuePolicy::Latest,
        _ => QueuePolicy::Lossless,
    });
    Some((
        kind,
        ServiceSettings {
            policy,
            max_depth,
            consumers,
        },
    ))
}

/// How a node learns it should stop: the launcher's flag (threads) or a signal (processes).
#[derive(Clone, Default)]
pub struct StopFlag(Arc<AtomicBool>);

impl StopFlag {
    pub fn new() -> Self {
        Self::default()
    }
    pub fn set(&self) {
        self.0.store(true, Ordering::SeqCst);
    }
    pub fn is_set(&self) -> bool {
        self.0.load(Ordering::SeqCst)
    }
    pub fn shared(&self) -> Arc<AtomicBool> {
        Arc::clone(&self.0)
    }
}

struct NodePorts {
    node: IpcNode,
    wake: WakeListener,
    control: Waker,
    inputs: Vec<BoundInput>,
}

fn open_ports(
    graph: &Graph,
    registry: &Registry,
    spec: &NodeSpec,
    info: &OperatorInfo,
) -> Result<NodePorts, TransportError> {
    let node = create_node(&format!("{}/{}", graph_instance(&graph.name), spec.id))?;
    let wake = WakeListener::open(&node, &wake_service_name(&graph.name, &spec.id))?;
    let control = Waker::open(&node, &control_service_name(&graph.name))?;
    let mut inputs = Vec::new();
    // Drained in the operator's declared order, not the YAML's: an operator can rely on seeing
    // one input's messages before another's that were sent later.
    for declared in info.inputs {
        let Some(input) = spec.inputs.iter().find(|input| input.name == declared.name) else {
            continue;
        };
        let Some((_, settings)) =
            service_settings(graph, registry, &input.source.node, &input.source.output)
        else {
            continue;
        };
        let (policy, depth) = effective_queue(input, declared.kind);
        let service = output_service_name(&graph.name, &input.source.node, &input.source.output);
        let port = match declared.kind {
            MessageKind::Frame => {
                InputPort::Frame(FrameInput::open(&node, &service, settings, depth)?)
            }
            kind => InputPort::Message(open_message_input(&node, kind, &service, settings, depth)?),
        };
        inputs.push(BoundInput {
            name: input.name.clone(),
            policy,
            port,
            superseded: 0,
            malformed: 0,
        });
    }
    Ok(NodePorts {
        node,
        wake,
        control,
        inputs,
    })
}

fn open_outputs(
    graph: &Graph,
    registry: &Registry,
    spec: &NodeSpec,
    node: &IpcNode,
) -> Result<HashMap<String, OutputPort>, TransportError> {
    let mut outputs = HashMap::new();
    for output in &spec.outputs {
        let Some((kind, settings)) = service_settings(graph, registry, &spec.id, &output.name)
        else {
            continue;
        };
        let wakes: Vec<String> = graph
            .consumers_of(&spec.id, &output.name)
            .map(|(consumer, _)| wake_service_name(&graph.name, &consumer.id))
            .collect();
        let service = output_service_name(&graph.name, &spec.id, &output.name);
        outputs.insert(
            output.name.clone(),
            open_output(node, kind, &service, settings, &wakes)?,
        );
    }
    Ok(outputs)
}

fn panic_message(payload: &(dyn std::any::Any + Send)) -> String {
    payload
        .downcast_ref::<&str>()
        .map(|s| (*s).to_owned())
        .or_else(|| payload.downcast_ref::<String>().cloned())
        .unwrap_or_else(|| "panic with a non-string payload".to_owned())
}

/// Runs node `index` of `graph` until it is stopped; used for thread and process nodes alike.
pub fn run_node(
    graph: &Graph,
    registry: &Registry,
    index: usize,
    stop: &StopFlag,
) -> Result<(), NodeFailure> {
    let spec = &graph.nodes[index];
    let failure = |reason: String| NodeFailure {
        node: spec.id.clone(),
        reason,
    };
    let _span = info_span!("node", id = %spec.id, operator = %spec.operator).entered();
    let info = registry
        .get(&spec.operator)
        .ok_or_else(|| failure(format!("unknown operator `{}`", spec.operator)))?;

    let mut ports = open_ports(graph, registry, spec, info).map_err(|e| failure(e.to_string()))?;
    let mut restarts = 0;
    let mut announced = false;
    loop {
        let attempt = catch_unwind(AssertUnwindSafe(|| {
            run_operator(
                graph,
                registry,
                spec,
                info,
                index,
                &mut ports,
                stop,
                &mut announced,
            )
        }));
        let reason = match attempt {
            Ok(Ok(())) => return Ok(()),
            Ok(Err(error)) => error.to_string(),
            Err(payload) => format!("panicked: {}", panic_message(payload.as_ref())),
        };
        if spec.restart == RestartPolicy::OnFailure && restarts < MAX_RESTARTS && !stop.is_set() {
            restarts += 1;
            warn!(
                restart = restarts,
                max = MAX_RESTARTS,
                "{reason}; restarting the operator"
            );
            std::thread::sleep(Duration::from_millis(100 * u64::from(restarts)));
            continue;
        }
        error!("{reason}");
        return Err(failure(reason));
    }
}

/// Waits for the launcher's next start-up step: `WAKE_CONNECT` (connect, then report) or
/// `WAKE_GO` (run; what a node restarted after start-up gets at once). `None`: stop instead.
fn await_launcher(
    ports: &NodePorts,
    stop: &StopFlag,
) -> Result<Option<iceoryx2::prelude::EventId>, TransportError> {
    let mut step = None;
    while step.is_none() {
        if stop.is_set() {
            return Ok(None);
        }
        ports.wake.wait(STOP_POLL, |id| {
            if id == WAKE_GO || id == WAKE_CONNECT {
                step = Some(id);
            } else if id == WAKE_STOP {
                stop.set();
            }
        })?;
    }
    Ok(step)
}

impl NodePorts {
    fn connect_inputs(&self) -> Result<(), TransportError> {
        self.inputs.iter().try_for_each(|input| match &input.port {
            InputPort::Frame(port) => port.connect(),
            InputPort::Message(port) => port.connect(),
        })
    }
}

#[allow(clippy::too_many_arguments)]
fn run_operator(
    graph: &Graph,
    registry: &Registry,
    spec: &NodeSpec,
    info: &OperatorInfo,
    index: usize,
    ports: &mut NodePorts,
    stop: &StopFlag,
    announced: &mut bool,
) -> Result<(), OperatorError> {
    let mut ctx = Context {
        node_id: spec.id.clone(),
        wired_inputs: spec.inputs.iter().map(|input| input.name.clone()).collect(),
        graph_name: graph.name.clone(),
        outputs: open_outputs(graph, registry, spec, &ports.node)?,
        timer_period: None,
        stop_graph_requested: false,
    };
    let mut operator = (info.construct)(&spec.params, &mut ctx)?;

    if !*announced {
        // Every port exists before anyone sends: no lossless message is published into a void.
        // Then every input attaches to its publishers before anyone sends: a publisher drops a
        // lossless sample when the queue is full and its subscriber has not attached yet.
        ports
            .control
            .notify(iceoryx2::prelude::EventId::new(CONTROL_READY_BASE + index))?;
        let Some(phase) = await_launcher(ports, stop)? else {
            return Ok(());
        };
        ports.connect_inputs()?;
        if phase == WAKE_CONNECT {
            ports.control.notify(iceoryx2::prelude::EventId::new(
                CONTROL_CONNECTED_BASE + index,
            ))?;
            if await_launcher(ports, stop)?.is_none() {
                return Ok(());
            }
        }
        *announced = true;
        debug!("running");
    }

    let mut next_tick = ctx.timer_period.map(|period| Instant::now() + period);
    let mut stop_reported = false;
    loop {
        if ctx.stop_graph_requested && !stop_reported {
            ports.control.notify(CONTROL_STOP_REQUEST)?;
            stop_reported = true;
        }
        if stop.is_set() {
            break;
        }
        let timeout = match (spec.wait, next_tick) {
            (WaitMode::Poll, _) => {
                std::hint::spin_loop();
                Duration::ZERO
            }
            (WaitMode::Event, Some(deadline)) => deadline
                .saturating_duration_since(Instant::now())
                .min(STOP_POLL),
            (WaitMode::Event, None) => STOP_POLL,
        };
        ports.wake.wait(timeout, |id| {
            if id == WAKE_STOP {
                stop.set();
            }
        })?;
        for input in &mut ports.inputs {
            deliver(input, operator.as_mut(), &mut ctx)?;
        }
        if let Some(deadline) = next_tick {
            if Instant::now() >= deadline {
                operator.on_event(Event::Timer, &mut ctx)?;
                next_tick = ctx.timer_period.map(|period| {
                    let next = deadline + period;
                    // A slow operator skips ticks instead of bursting to catch up.
                    if next < Instant::now() {
                        Instant::now() + period
                    } else {
                        next
                    }
                });
            }
        } else {
            next_tick = ctx.timer_period.map(|period| Instant::now() + period);
        }
    }
    for input in &ports.inputs {
        if input.superseded > 0 || input.malformed > 0 {
            info!(
                input = %input.name,
                superseded = input.superseded,
                malformed = input.malformed,
                "input statistics"
            );
        }
    }
    operator.on_event(Event::Stop, &mut ctx)
}

/// Hands every waiting sample of one input to `handle`, oldest first; a `latest` input hands
/// over only the newest and counts the others as superseded.
fn drain<T>(
    policy: QueuePolicy,
    superseded: &mut u64,
    mut receive: impl FnMut() -> Result<Option<T>, TransportError>,
    mut handle: impl FnMut(T) -> Result<(), OperatorError>,
) -> Result<(), OperatorError> {
    let mut pending = receive()?;
    while let Some(sample) = pending {
        let next = receive()?;
        if policy == QueuePolicy::Latest && next.is_some() {
            *superseded += 1;
        } else {
            handle(sample)?;
        }
        pending = next;
    }
    Ok(())
}

fn deliver(
    input: &mut BoundInput,
    operator: &mut dyn DynOperator,
    ctx: &mut Context,
) -> Result<(), OperatorError> {
    let name = input.name.as_str();
    match &input.port {
        InputPort::Frame(port) => {
            let malformed = &mut input.malformed;
            drain(
                input.policy,
                &mut input.superseded,
                || port.receive(),
                |sample| {
                    if sample.user_header().payload_len() != Some(sample.payload().len()) {
                        *malformed += 1;
                        warn!(
                            input = %name,
                            header = ?sample.user_header(),
                            bytes = sample.payload().len(),
                            "dropping a frame whose header does not describe its payload"
                        );
                        return Ok(());
                    }
                    let frame = Frame {
                        sample: &sample,
                        received_at: Instant::now(),
                    };
                    operator.on_event(
                        Event::Input {
                            input: name,
                            data: InputData::Frame(frame),
                        },
                        ctx,
                    )
                },
            )
        }
        InputPort::Message(port) => drain(
            input.policy,
            &mut input.superseded,
            || port.receive(),
            |message| {
                operator.on_event(
                    Event::Input {
                        input: name,
                        data: InputData::Message(message),
                    },
                    ctx,
                )
            },
        ),
    }
}
