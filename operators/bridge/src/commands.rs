//! bridge/zenoh's incoming side: `cmd/optimize` and `cmd/params` checked, rate-limited and sent
//! into the graph, and `status` answered.

use std::time::Instant;

use nighthawk_messages::{TriggerEvent, TriggerReason};
use nighthawk_runtime::OperatorError;
use nighthawk_zenoh::keys::{Command, Telemetry};
use nighthawk_zenoh::wire::{parse_payload, CommandReply, OptimizeCommand, ParamsCommand};
use tracing::{debug, info, warn};
use zenoh::bytes::Encoding;
use zenoh::Wait;

use crate::zenoh::Bridge;

/// The longest `reason` a `cmd/optimize` may carry.
const MAX_REASON_CHARS: usize = 200;

impl Bridge {
    /// ROS 2 calls of the optimize service, under the same rate limit as `cmd/optimize` (the
    /// ACL of `nighthawk security init` lets only the operator call either).
    fn poll_ros2_service(&mut self) {
        let Some(ros2) = &self.ros2 else {
            return;
        };
        let (key, name) = (ros2.service_key.clone(), ros2.service_name.clone());
        let mut calls = Vec::new();
        while let Ok(Some(query)) = ros2.service.try_recv() {
            calls.push(query);
        }
        for query in calls {
            // A dropped call is finalised unanswered, as a dropped `cmd/optimize` query is.
            if !self.limit.allow(&key, Instant::now()) {
                continue;
            }
            let outcome = self.request_episode(Some(format!("ROS 2 service {name}")));
            let reply = self.record_reply(name.clone(), outcome);
            if let Some(ros2) = &self.ros2 {
                ros2.reply(&query, reply.ok, &reply.detail);
            }
        }
    }

    /// Puts what the rate limit dropped since the last report on telemetry/command (once a
    /// second at most, so a flood does not become a flood of reports).
    pub(crate) fn report_dropped(&mut self) {
        let total = self.limit.dropped_total();
        if total == self.dropped_reported {
            // A flood congests the very links this report travels on, and telemetry puts are
            // dropped under congestion: the last report is restated once, a heartbeat later.
            if let Some(reply) = self.drop_report_to_restate.take() {
                self.put_json(Telemetry::Command, &reply);
            }
            return;
        }
        let since = total - self.dropped_reported;
        self.dropped_reported = total;
        self.status.commands_dropped = self.limit.dropped().clone();
        warn!(dropped = since, "commands dropped by the rate limit");
        let reply = CommandReply {
            command: "rate-limit".to_owned(),
            ok: false,
            detail: format!(
                "dropped {since} command(s) over the per-key rate limit (command_rate_hz); total per key: {}",
                serde_json::to_string(&self.status.commands_dropped).unwrap_or_default()
            ),
        };
        self.put_json(Telemetry::Command, &reply);
        self.drop_report_to_restate = Some(reply);
    }

    /// Checks a command and, if it is sound, sends it into the graph.
    pub(crate) fn handle_command(
        &mut self,
        key: &str,
        payload: &[u8],
    ) -> Result<CommandReply, OperatorError> {
        let name = key.rsplit('/').next().unwrap_or(key).to_owned();
        let outcome = match self.keys.parse_command(key) {
            None => Err(format!(
                "unknown command `{key}`; known: {}",
                Command::ALL
                    .iter()
                    .map(|c| self.keys.command(*c))
                    .collect::<Vec<_>>()
                    .join(", ")
            )),
            Some(Command::Optimize) => self.command_optimize(payload),
            Some(Command::Params) => self.command_params(payload),
        };
        Ok(self.record_reply(name, outcome))
    }

    /// Counts, logs and reports a command's outcome on telemetry/command.
    pub(crate) fn record_reply(
        &mut self,
        name: String,
        outcome: Result<String, String>,
    ) -> CommandReply {
        let reply = match outcome {
            Ok(detail) => {
                self.status.commands_accepted += 1;
                info!(command = name, "command accepted: {detail}");
                CommandReply {
                    command: name,
                    ok: true,
                    detail,
                }
            }
            Err(reason) => {
                self.status.commands_rejected += 1;
                warn!(command = name, "command rejected: {reason}");
                CommandReply {
                    command: name,
                    ok: false,
                    detail: reason,
                }
            }
        };
        self.put_json(Telemetry::Command, &reply);
        reply
    }

    pub(crate) fn command_optimize(&mut self, payload: &[u8]) -> Result<String, String> {
        let command: OptimizeCommand = parse_payload(payload)?;
        // The reason is logged and echoed on telemetry/command: a megabyte of it would be both.
        if command
            .reason
            .as_ref()
            .is_some_and(|r| r.chars().count() > MAX_REASON_CHARS)
        {
            return Err(format!(
                "reason is longer than {MAX_REASON_CHARS} characters"
            ));
        }
        self.request_episode(command.reason)
    }

    /// Starts an episode through the trigger's `command` input: `cmd/optimize` and the ROS 2
    /// service.
    pub(crate) fn request_episode(&mut self, reason: Option<String>) -> Result<String, String> {
        let Some(output) = &self.optimize else {
            return Err(
                "this graph does not wire the bridge's `optimize` output to a trigger".into(),
            );
        };
        self.seq += 1;
        output
            .send(TriggerEvent {
                seq: self.seq,
                frame_seq: self.status.score.as_ref().map_or(0, |s| s.frame_seq),
                reason: TriggerReason::Command as u32,
                _reserved: 0,
                score_value: f64::NAN,
                optimum_value: f64::NAN,
                noise_sigma: f64::NAN,
            })
            .map_err(|e| format!("cannot reach the trigger: {e}"))?;
        Ok(format!(
            "optimisation requested{}",
            reason.map(|r| format!(" ({r})")).unwrap_or_default()
        ))
    }

    pub(crate) fn command_params(&mut self, payload: &[u8]) -> Result<String, String> {
        let command: ParamsCommand = parse_payload(payload)?;
        command.to_update(self.seq + 1)?;
        if self.params.is_none() {
            return Err("this graph does not wire the bridge's `params` output".into());
        }
        let merged = self.pending_params.take().unwrap_or_default();
        self.pending_params = Some(ParamsCommand {
            epsilon: command.epsilon.or(merged.epsilon),
            epsilon_rel: command.epsilon_rel.or(merged.epsilon_rel),
            consecutive: command.consecutive.or(merged.consecutive),
            max_evaluations: command.max_evaluations.or(merged.max_evaluations),
        });
        Ok(format!(
            "params sent: {}",
            serde_json::to_string(&command).unwrap_or_default()
        ))
    }

    /// Sends the params commands of one poll as one update. The params edge is lossless and the
    /// graph is a cycle: thousands of updates a second would fill a queue, block this node, and
    /// through its own inputs the loop. Merged, at most one update a poll goes out.
    pub(crate) fn send_pending_params(&mut self) -> Result<(), OperatorError> {
        let (Some(command), Some(output)) = (self.pending_params.take(), &self.params) else {
            return Ok(());
        };
        self.seq += 1;
        let update = command
            .to_update(self.seq)
            .map_err(|reason| OperatorError::Failed(format!("merged params: {reason}")))?;
        output
            .send(update)
            .map_err(|e| OperatorError::Failed(format!("cannot reach the trigger/optimiser: {e}")))
    }

    pub(crate) fn poll_commands(&mut self) -> Result<(), OperatorError> {
        while let Ok(Some(sample)) = self.commands.try_recv() {
            let key = sample.key_expr().as_str().to_owned();
            if self.limit.allow(&key, Instant::now()) {
                self.handle_command(&key, &sample.payload().to_bytes())?;
            }
        }
        while let Ok(Some(query)) = self.command_queries.try_recv() {
            let key = query.key_expr().as_str().to_owned();
            // A dropped query is finalised unanswered: the client sees no reply, not a hang.
            if !self.limit.allow(&key, Instant::now()) {
                continue;
            }
            let payload = query
                .payload()
                .map(|p| p.to_bytes().into_owned())
                .unwrap_or_default();
            let reply = self.handle_command(&key, &payload)?;
            let body = serde_json::to_vec(&reply).unwrap_or_default();
            let sent = if reply.ok {
                query
                    .reply(query.key_expr().clone(), body)
                    .encoding(Encoding::APPLICATION_JSON)
                    .wait()
            } else {
                query
                    .reply_err(body)
                    .encoding(Encoding::APPLICATION_JSON)
                    .wait()
            };
            if let Err(error) = sent {
                debug!(key, "command reply not delivered: {error}");
            }
        }
        self.poll_ros2_service();
        self.send_pending_params()?;
        while let Ok(Some(query)) = self.status_queries.try_recv() {
            self.status.uptime_s = self.started.elapsed().as_secs_f64();
            self.status.commands_dropped = self.limit.dropped().clone();
            let body = serde_json::to_vec(&self.status).unwrap_or_default();
            if let Err(error) = query
                .reply(query.key_expr().clone(), body)
                .encoding(Encoding::APPLICATION_JSON)
                .wait()
            {
                debug!("status reply not delivered: {error}");
            }
        }
        Ok(())
    }
}
