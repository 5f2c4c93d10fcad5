//! `zenoh`: the setpoint as JSON on a key, for an LED node outside the graph (a ROS 2 node behind
//! a Zenoh bridge, a microcontroller on the network). The node on the other side is expected to
//! run a watchdog of its own: this driver's safe-level puts only reach it while the network does.

use nighthawk_zenoh::keys::Keys;
/// The session parameters, the same as `bridge/zenoh`'s `zenoh:`.
pub use nighthawk_zenoh::ZenohParams;
use serde::{Deserialize, Serialize};
use zenoh::bytes::Encoding;
use zenoh::Wait;

use crate::{duty_8bit, Backend, LedError, Link};

/// What is put on the key for every setpoint and every safe-level write.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct LedCmd {
    /// Fraction of the LED's maximum, after the safety limits.
    pub led_power: f32,
    /// The same as the Teensy firmware's 8-bit duty, round(P · 255).
    pub duty: u8,
    /// The frame whose score this setpoint answers (the newest one for a watchdog write).
    pub frame_seq: u64,
}

/// The key an LED node of robot `robot` listens on: `nighthawk/<robot>/led/cmd`.
pub fn default_key(robot: &str) -> Result<String, LedError> {
    let keys = Keys::new(robot).map_err(|e| LedError::Config {
        driver: ZenohLed::DRIVER,
        reason: e.to_string(),
    })?;
    Ok(format!("nighthawk/{}/led/cmd", keys.robot()))
}

/// The session when `zenoh:` is not given: a peer that listens nowhere (so it never takes the port
/// of a `bridge/zenoh` node in the same graph) and finds the LED node by multicast scouting.
pub fn default_session() -> ZenohParams {
    ZenohParams {
        listen: Some(Vec::new()),
        multicast_scouting: Some(true),
        ..ZenohParams::default()
    }
}

pub struct ZenohLed {
    key: String,
    session: ZenohParams,
}

impl ZenohLed {
    pub fn new(key: String, session: ZenohParams) -> Result<Self, LedError> {
        let config = |reason: String| LedError::Config {
            driver: Self::DRIVER,
            reason,
        };
        match zenoh::key_expr::KeyExpr::try_from(key.as_str()) {
            Ok(expr) if expr.is_wild() => {
                return Err(config(format!(
                    "key `{key}` has a wildcard: a put needs one concrete key, e.g. nighthawk/spot/led/cmd"
                )))
            }
            Ok(_) => {}
            Err(e) => return Err(config(format!("key `{key}` is not a Zenoh key expression: {e}"))),
        }
        // Reads the config file too, so a missing or broken one fails at start, not at the first put.
        session.config().map_err(|e| config(e.to_string()))?;
        Ok(Self { key, session })
    }
}

impl Backend for ZenohLed {
    type Link = ZenohLink;
    const DRIVER: &'static str = "zenoh";

    fn device(&self) -> String {
        format!("key {}", self.key)
    }

    fn open(&self) -> Result<ZenohLink, LedError> {
        let session = self.session.open().map_err(|e| LedError::Device {
            driver: Self::DRIVER,
            device: self.device(),
            reason: e.to_string(),
        })?;
        Ok(ZenohLink {
            session,
            key: self.key.clone(),
        })
    }
}

pub struct ZenohLink {
    session: zenoh::Session,
    key: String,
}

impl Link for ZenohLink {
    fn write(&mut self, power: f32, frame_seq: u64) -> Result<f32, LedError> {
        let command = LedCmd {
            led_power: power,
            duty: duty_8bit(power),
            frame_seq,
        };
        let error = |reason: String| LedError::Device {
            driver: ZenohLed::DRIVER,
            device: format!("key {}", self.key),
            reason,
        };
        let payload = serde_json::to_vec(&command).map_err(|e| error(e.to_string()))?;
        self.session
            .put(&self.key, payload)
            .encoding(Encoding::APPLICATION_JSON)
            .wait()
            .map_err(|e| error(format!("put failed: {e}")))?;
        Ok(power)
    }
}

#[cfg(test)]
mod tests {
    use std::time::{Duration, Instant};

    use super::*;
    use crate::{Guarded, LedDriver, Safety};

    fn free_port() -> u16 {
        std::net::TcpListener::bind("127.0.0.1:0")
            .and_then(|listener| listener.local_addr())
            .expect("a free port")
            .port()
    }

    fn session(listen: Vec<String>, connect: Vec<String>) -> ZenohParams {
        ZenohParams {
            listen: Some(listen),
            connect: Some(connect),
            ..ZenohParams::default()
        }
    }

    #[test]
    fn setpoints_and_the_watchdog_reach_a_subscriber_as_json() {
        let endpoint = format!("tcp/127.0.0.1:{}", free_port());
        let node = session(vec![endpoint.clone()], Vec::new())
            .open()
            .expect("LED node session");
        let key = default_key("rig-1").expect("key");
        assert_eq!(key, "nighthawk/rig-1/led/cmd");
        let commands = node.declare_subscriber(&key).wait().expect("subscriber");
        let driver = ZenohLed::new(key, session(Vec::new(), vec![endpoint])).expect("params");
        let mut led = Guarded::new(driver, Safety::new(0.6, 0.2, 400).expect("limits"))
            .expect("session opens");
        let receive = |timeout: Duration| -> Option<LedCmd> {
            let sample = commands.recv_timeout(timeout).expect("subscriber open")?;
            assert_eq!(sample.encoding(), &Encoding::APPLICATION_JSON);
            Some(serde_json::from_slice(&sample.payload().to_bytes()).expect("LedCmd JSON"))
        };
        let at_open = LedCmd {
            led_power: 0.2,
            duty: 51,
            frame_seq: 0,
        };
        // A put right after two peers meet can be lost: send until one arrives.
        let started = Instant::now();
        let first = loop {
            assert_eq!(led.set_power(1.5, 7).expect("applied"), 0.6);
            match receive(Duration::from_millis(100)) {
                // The safe level the driver sets when it opens, if the peers met that early.
                Some(command) if command == at_open => {}
                Some(command) => break command,
                None => {}
            }
            assert!(
                started.elapsed() < Duration::from_secs(10),
                "nothing arrived"
            );
        };
        assert_eq!(
            first,
            LedCmd {
                led_power: 0.6,
                duty: 153,
                frame_seq: 7
            }
        );
        // Setpoints stop: the watchdog's safe level follows, with the newest frame_seq.
        let started = Instant::now();
        let safe = loop {
            let command = receive(Duration::from_secs(5)).expect("the watchdog's put");
            if command.led_power != 0.6 {
                break command;
            }
        };
        assert!(started.elapsed() >= Duration::from_millis(200));
        assert_eq!(
            safe,
            LedCmd {
                led_power: 0.2,
                duty: 51,
                frame_seq: 7
            }
        );
    }

    #[test]
    fn bad_keys_and_endpoints_are_refused() {
        let error = |r: Result<ZenohLed, LedError>| r.err().expect("refused").to_string();
        assert!(
            error(ZenohLed::new("nighthawk/*/led".into(), default_session())).contains("wildcard")
        );
        assert!(error(ZenohLed::new(
            "a/b".into(),
            session(Vec::new(), vec!["udp/1.2.3.4:5".into()])
        ))
        .contains("udp/1.2.3.4:5"));
        assert!(default_key("bad/robot").is_err());
    }
}
