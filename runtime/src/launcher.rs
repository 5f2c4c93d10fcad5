//! Starts every node of a graph (threads and isolated processes), supervises them, and stops
//! them in dataflow order.

use std::collections::{HashSet, VecDeque};
use std::path::PathBuf;
use std::process::{Child, Command};
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;
use std::thread::JoinHandle;
use std::time::{Duration, Instant};

use tracing::{debug, error, info, warn};

use crate::error::{NodeFailure, RunError, TransportError};
use crate::graph::{Graph, ProcessMode, RestartPolicy};
use crate::node::{run_node, StopFlag, MAX_RESTARTS};
use crate::ports::{
    control_service_name, create_node, graph_instance, launch_id, wake_service_name, WakeListener,
    Waker, CONTROL_CONNECTED_BASE, CONTROL_READY_BASE, CONTROL_STOP_REQUEST, LAUNCHER_PID_ENV,
    WAKE_CONNECT, WAKE_GO, WAKE_STOP,
};
use crate::registry::Registry;

#[derive(Debug, Clone)]
pub struct LaunchOptions {
    /// The `nighthawk` executable, for isolated nodes (`nighthawk node --graph … --node …`).
    pub exe: PathBuf,
    /// How long every node gets to open its ports and construct its operator.
    pub start_timeout: Duration,
    /// How long one node gets to stop before it is killed.
    pub stop_timeout: Duration,
}

impl LaunchOptions {
    pub fn new(exe: PathBuf) -> Self {
        Self {
            exe,
            start_timeout: Duration::from_secs(60),
            stop_timeout: Duration::from_secs(5),
        }
    }
}

/// Why the graph stopped, when it stopped cleanly.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum StopCause {
    /// SIGINT or SIGTERM.
    Signal,
    /// A node asked for it (for example, the mission is over).
    Requested,
}

enum Running {
    Thread(Option<JoinHandle<Result<(), NodeFailure>>>, StopFlag),
    Process { child: Child, respawns: u32 },
    Finished,
}

struct Slot {
    id: String,
    running: Running,
}

/// Dataflow order, sources first; cycles are entered at the node written first in the file.
pub fn stop_order(graph: &Graph) -> Vec<usize> {
    let index_of = |id: &str| graph.nodes.iter().position(|n| n.id == id);
    let mut indegree: Vec<usize> = graph
        .nodes
        .iter()
        .map(|node| {
            node.inputs
                .iter()
                .filter(|i| index_of(&i.source.node).is_some())
                .count()
        })
        .collect();
    let mut order = Vec::with_capacity(graph.nodes.len());
    let mut done = HashSet::new();
    while order.len() < graph.nodes.len() {
        let start = (0..graph.nodes.len())
            .filter(|i| !done.contains(i))
            .min_by_key(|&i| (indegree[i], i))
            .unwrap_or(0);
        let mut queue = VecDeque::from([start]);
        while let Some(current) = queue.pop_front() {
            if !done.insert(current) {
                continue;
            }
            order.push(current);
            for (consumer_index, consumer) in graph.nodes.iter().enumerate() {
                for input in &consumer.inputs {
                    if input.source.node == graph.nodes[current].id
                        && !done.contains(&consumer_index)
                    {
                        indegree[consumer_index] = indegree[consumer_index].saturating_sub(1);
                        if indegree[consumer_index] == 0 {
                            queue.push_back(consumer_index);
                        }
                    }
                }
            }
        }
    }
    order
}

fn spawn_process(exe: &PathBuf, graph: &Graph, id: &str) -> Result<Child, RunError> {
    use std::os::unix::process::CommandExt;
    let mut command = Command::new(exe);
    command
        .arg("node")
        .arg("--graph")
        .arg(&graph.file)
        .arg("--node")
        .arg(id)
        .env(LAUNCHER_PID_ENV, launch_id().to_string())
        // Its own process group: a terminal's Ctrl-C reaches the launcher only, which then
        // stops nodes in order instead of all at once.
        .process_group(0);
    command.spawn().map_err(|error| RunError::Spawn {
        node: id.to_owned(),
        exe: exe.display().to_string(),
        reason: error.to_string(),
    })
}

/// Installs SIGINT/SIGTERM handlers that set the returned flag.
pub fn termination_flag() -> Result<Arc<AtomicBool>, RunError> {
    let flag = Arc::new(AtomicBool::new(false));
    for signal in [signal_hook::consts::SIGINT, signal_hook::consts::SIGTERM] {
        signal_hook::flag::register(signal, Arc::clone(&flag))
            .map_err(|e| RunError::Signals(e.to_string()))?;
    }
    Ok(flag)
}

/// Runs the graph until a signal or a node's stop request, then stops every node in order.
pub fn run_graph(
    graph: &Graph,
    registry: &Registry,
    options: &LaunchOptions,
) -> Result<StopCause, RunError> {
    let terminate = termination_flag()?;
    let launcher = create_node(&format!("{}/_launcher", graph_instance(&graph.name)))?;
    // Resources of processes that died without cleaning up (a crash, SIGKILL) would make our
    // services fail to open.
    let cleanup = launcher.try_cleanup_dead_nodes();
    if cleanup.cleanups > 0 || cleanup.failed_cleanups > 0 {
        info!(
            removed = cleanup.cleanups,
            failed = cleanup.failed_cleanups,
            "cleaned up stale iceoryx2 nodes"
        );
    }
    let control = WakeListener::open(&launcher, &control_service_name(&graph.name))?;
    let wakers: Vec<Waker> = graph
        .nodes
        .iter()
        .map(|node| Waker::open(&launcher, &wake_service_name(&graph.name, &node.id)))
        .collect::<Result<_, TransportError>>()?;

    let mut slots = Vec::with_capacity(graph.nodes.len());
    for (index, spec) in graph.nodes.iter().enumerate() {
        let running = match spec.process {
            ProcessMode::Thread => {
                let stop = StopFlag::new();
                let (graph, registry, thread_stop) =
                    (graph.clone(), registry.clone(), stop.clone());
                let handle = std::thread::Builder::new()
                    .name(spec.id.clone())
                    .spawn(move || run_node(&graph, &registry, index, &thread_stop))
                    .map_err(|error| RunError::Spawn {
                        node: spec.id.clone(),
                        exe: "thread".to_owned(),
                        reason: error.to_string(),
                    })?;
                Running::Thread(Some(handle), stop)
            }
            ProcessMode::Isolated => Running::Process {
                child: spawn_process(&options.exe, graph, &spec.id)?,
                respawns: 0,
            },
        };
        slots.push(Slot {
            id: spec.id.clone(),
            running,
        });
    }

    let outcome = supervise(graph, options, &control, &wakers, &mut slots, &terminate);
    let stop_failures = stop_all(graph, options, &wakers, &mut slots);
    let mut failures = match outcome {
        Ok(cause) if stop_failures.is_empty() => return Ok(cause),
        Ok(_) => Vec::new(),
        Err(SuperviseError::Nodes(failures)) => failures,
        Err(SuperviseError::Fatal(error)) => return Err(error),
    };
    failures.extend(stop_failures);
    Err(RunError::NodesFailed(failures))
}

enum SuperviseError {
    Nodes(Vec<NodeFailure>),
    Fatal(RunError),
}

impl From<TransportError> for SuperviseError {
    fn from(error: TransportError) -> Self {
        SuperviseError::Fatal(error.into())
    }
}

/// Checks a node without blocking; `Some` once it has ended, with its failure if it failed.
fn poll_exit(
    slot: &mut Slot,
    graph: &Graph,
    options: &LaunchOptions,
    index: usize,
) -> Result<Option<Option<NodeFailure>>, RunError> {
    let id = slot.id.clone();
    match &mut slot.running {
        Running::Finished => Ok(None),
        Running::Thread(handle, _) => {
            if !handle.as_ref().is_some_and(JoinHandle::is_finished) {
                return Ok(None);
            }
            let result = handle.take().map(JoinHandle::join);
            slot.running = Running::Finished;
            Ok(Some(match result {
                Some(Ok(Ok(()))) | None => None,
                Some(Ok(Err(failure))) => Some(failure),
                Some(Err(_)) => Some(NodeFailure {
                    node: id,
                    reason: "its thread panicked outside the operator".to_owned(),
                }),
            }))
        }
        Running::Process { child, respawns } => {
            let status = match child.try_wait() {
                Ok(Some(status)) => status,
                Ok(None) => return Ok(None),
                Err(error) => {
                    return Ok(Some(Some(NodeFailure {
                        node: id,
                        reason: format!("cannot query its process: {error}"),
                    })))
                }
            };
            if status.success() {
                slot.running = Running::Finished;
                return Ok(Some(None));
            }
            let restart = graph.nodes[index].restart == RestartPolicy::OnFailure;
            if restart && *respawns < MAX_RESTARTS {
                *respawns += 1;
                warn!(node = %id, %status, respawn = *respawns, "isolated node exited; starting it again");
                *child = spawn_process(&options.exe, graph, &id)?;
                return Ok(None);
            }
            let pid = child.id();
            slot.running = Running::Finished;
            Ok(Some(Some(NodeFailure {
                node: id,
                reason: format!("its process (pid {pid}) exited with {status}"),
            })))
        }
    }
}

/// Start-up in two steps, so no sample is sent into a connection whose subscriber has not
/// attached: every node reports READY once its ports exist, then is told to CONNECT its inputs
/// and reports CONNECTED, and only when all have does anyone GO. A node that restarts during
/// start-up announces itself again and is sent whichever step the others are at.
struct StartupBarrier {
    ready: Vec<bool>,
    connected: Vec<bool>,
    all_ready: bool,
    all_connected: bool,
}

impl StartupBarrier {
    fn new(nodes: usize) -> Self {
        Self {
            ready: vec![false; nodes],
            connected: vec![false; nodes],
            all_ready: false,
            all_connected: false,
        }
    }

    /// Feeds one control event; returns the wake-ups to send as (node index, event).
    fn on_event(&mut self, event: usize) -> Vec<(usize, iceoryx2::prelude::EventId)> {
        let nodes = self.ready.len();
        let mut wakes = Vec::new();
        if let Some(index) = event
            .checked_sub(CONTROL_CONNECTED_BASE)
            .filter(|&i| i < nodes)
        {
            self.connected[index] = true;
            if !self.all_connected && self.connected.iter().all(|&c| c) {
                self.all_connected = true;
                debug!("all {nodes} nodes connected");
                wakes.extend((0..nodes).map(|i| (i, WAKE_GO)));
            }
        } else if let Some(index) = event.checked_sub(CONTROL_READY_BASE).filter(|&i| i < nodes) {
            self.ready[index] = true;
            if self.all_connected {
                wakes.push((index, WAKE_GO));
            } else if self.all_ready {
                // Ready again after a restart during the barrier: connect like everyone else.
                wakes.push((index, WAKE_CONNECT));
            } else if self.ready.iter().all(|&r| r) {
                self.all_ready = true;
                debug!("all {nodes} nodes ready");
                wakes.extend((0..nodes).map(|i| (i, WAKE_CONNECT)));
            }
        }
        wakes
    }

    /// The first node still holding up the start, if any.
    fn laggard(&self) -> Option<usize> {
        if self.all_connected {
            return None;
        }
        let pending = if self.all_ready {
            &self.connected
        } else {
            &self.ready
        };
        pending.iter().position(|&done| !done)
    }
}

fn supervise(
    graph: &Graph,
    options: &LaunchOptions,
    control: &WakeListener,
    wakers: &[Waker],
    slots: &mut [Slot],
    terminate: &AtomicBool,
) -> Result<StopCause, SuperviseError> {
    let started = Instant::now();
    let mut startup = StartupBarrier::new(slots.len());
    loop {
        let mut stop_requested = false;
        let mut events = Vec::new();
        control.wait(Duration::from_millis(50), |id| {
            if id == CONTROL_STOP_REQUEST {
                stop_requested = true;
            } else {
                events.push(id.as_value());
            }
        })?;
        for event in events {
            for (index, step) in startup.on_event(event) {
                wakers[index].notify(step)?;
            }
        }
        if let Some(laggard) = startup.laggard() {
            if started.elapsed() > options.start_timeout {
                return Err(SuperviseError::Fatal(RunError::StartTimeout {
                    node: slots[laggard].id.clone(),
                    seconds: options.start_timeout.as_secs(),
                }));
            }
        }

        let mut failures = Vec::new();
        for (index, slot) in slots.iter_mut().enumerate() {
            match poll_exit(slot, graph, options, index).map_err(SuperviseError::Fatal)? {
                Some(Some(failure)) => failures.push(failure),
                Some(None) => {
                    if let Running::Finished = slot.running {
                        // A node that ends by itself without being asked has nothing to run.
                        failures.push(NodeFailure {
                            node: slot.id.clone(),
                            reason: "ended before the graph was stopped".to_owned(),
                        });
                    }
                }
                None => {}
            }
        }
        if !failures.is_empty() {
            for failure in &failures {
                error!("{failure}");
            }
            return Err(SuperviseError::Nodes(failures));
        }
        if terminate.load(Ordering::SeqCst) {
            info!("termination signal: stopping the graph");
            return Ok(StopCause::Signal);
        }
        if stop_requested {
            info!("a node asked to stop the graph");
            return Ok(StopCause::Requested);
        }
    }
}

/// Stops nodes one at a time in dataflow order, so each one's consumers are still there to
/// drain what it sent last.
fn stop_all(
    graph: &Graph,
    options: &LaunchOptions,
    wakers: &[Waker],
    slots: &mut [Slot],
) -> Vec<NodeFailure> {
    let mut failures = Vec::new();
    for index in stop_order(graph) {
        let slot = &mut slots[index];
        if let Running::Thread(_, stop) = &slot.running {
            stop.set();
        }
        if let Err(error) = wakers[index].notify(WAKE_STOP) {
            warn!(node = %slot.id, "cannot notify stop: {error}");
        }
        let deadline = Instant::now() + options.stop_timeout;
        loop {
            match poll_exit(slot, graph, options, index) {
                Ok(Some(Some(failure))) => {
                    failures.push(failure);
                    break;
                }
                Ok(Some(None)) => break,
                Ok(None) if matches!(slot.running, Running::Finished) => break,
                Ok(None) => {}
                Err(error) => {
                    failures.push(NodeFailure {
                        node: slot.id.clone(),
                        reason: error.to_string(),
                    });
                    break;
                }
            }
            if Instant::now() > deadline {
                match &mut slot.running {
                    Running::Process { child, .. } => {
                        warn!(node = %slot.id, "did not stop in {:?}; killing it", options.stop_timeout);
                        let _ = child.kill();
                        let _ = child.wait();
                    }
                    Running::Thread(..) => {
                        warn!(node = %slot.id, "thread did not stop in {:?}; leaving it", options.stop_timeout);
                    }
                    Running::Finished => {}
                }
                failures.push(NodeFailure {
                    node: slot.id.clone(),
                    reason: format!("did not stop within {:?}", options.stop_timeout),
                });
                slot.running = Running::Finished;
                break;
            }
            std::thread::sleep(Duration::from_millis(5));
        }
    }
    failures
}

/// Entry point of `nighthawk node`: one isolated node in this process.
pub fn run_isolated_node(
    graph: &Graph,
    registry: &Registry,
    node_id: &str,
) -> Result<(), RunError> {
    let index = graph
        .nodes
        .iter()
        .position(|node| node.id == node_id)
        .ok_or_else(|| {
            RunError::NodesFailed(vec![NodeFailure {
                node: node_id.to_owned(),
                reason: format!("no node `{node_id}` in {}", graph.file.display()),
            }])
        })?;
    die_with_parent();
    let stop = StopFlag::new();
    for signal in [signal_hook::consts::SIGINT, signal_hook::consts::SIGTERM] {
        signal_hook::flag::register(signal, stop.shared())
            .map_err(|e| RunError::Signals(e.to_string()))?;
    }
    run_node(graph, registry, index, &stop).map_err(|failure| RunError::NodesFailed(vec![failure]))
}

/// An isolated node must not outlive a launcher that was killed outright.
fn die_with_parent() {
    // SAFETY: prctl(PR_SET_PDEATHSIG) only sets a flag on the calling process.
    unsafe {
        libc::prctl(libc::PR_SET_PDEATHSIG, libc::SIGTERM);
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn ready(index: usize) -> usize {
        CONTROL_READY_BASE + index
    }

    fn connected(index: usize) -> usize {
        CONTROL_CONNECTED_BASE + index
    }

    #[test]
    fn nobody_goes_before_every_node_has_connected() {
        let mut barrier = StartupBarrier::new(2);
        assert!(barrier.on_event(ready(1)).is_empty());
        assert_eq!(barrier.laggard(), Some(0));
        assert_eq!(
            barrier.on_event(ready(0)),
            vec![(0, WAKE_CONNECT), (1, WAKE_CONNECT)]
        );
        assert!(barrier.on_event(connected(0)).is_empty());
        assert_eq!(barrier.laggard(), Some(1));
        assert_eq!(
            barrier.on_event(connected(1)),
            vec![(0, WAKE_GO), (1, WAKE_GO)]
        );
        assert_eq!(barrier.laggard(), None);
    }

    #[test]
    fn a_node_restarted_during_start_up_joins_the_current_step() {
        let mut barrier = StartupBarrier::new(2);
        barrier.on_event(ready(0));
        barrier.on_event(ready(1));
        assert_eq!(barrier.on_event(ready(1)), vec![(1, WAKE_CONNECT)]);
        barrier.on_event(connected(0));
        barrier.on_event(connected(1));
        assert_eq!(barrier.on_event(ready(0)), vec![(0, WAKE_GO)]);
    }

    #[test]
    fn events_of_unknown_nodes_are_ignored() {
        let mut barrier = StartupBarrier::new(1);
        assert!(barrier.on_event(ready(5)).is_empty());
        assert!(barrier.on_event(connected(5)).is_empty());
        assert_eq!(barrier.laggard(), Some(0));
    }
}
