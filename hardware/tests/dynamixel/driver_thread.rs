//! The driver thread: a panic still makes the bus safe, the newest queued goal wins, the stop
//! event reaches a busy sink.

use std::sync::atomic::{AtomicBool, AtomicU32, Ordering};
use std::sync::mpsc::sync_channel;
use std::sync::{Arc, Mutex};
use std::time::Duration;

use softbci_hardware::dynamixel::spawn_dynamixel_on_port;
use softbci_hardware::motor::{
    FaultKind, MotorAngles, MotorBus, MotorDriver, MotorDriverConfig, MotorError, MotorEvent,
    ServoStatus, StopReason,
};
use softbci_hardware::sink::Sink;

use super::{IDS, config, emulator, next_state, wait_stopped};

/// A bus that panics on demand, recording whether it was made safe.
struct PanickingBus {
    panic_on_write: Arc<AtomicBool>,
    safe_calls: Arc<AtomicU32>,
    goals: Arc<Mutex<Vec<MotorAngles>>>,
}

impl MotorBus for PanickingBus {
    fn ids(&self) -> [u8; 4] {
        IDS
    }
    fn write_goal_rad(&mut self, goal_rad: &MotorAngles) -> Result<(), MotorError> {
        assert!(
            !self.panic_on_write.load(Ordering::SeqCst),
            "injected panic"
        );
        self.goals.lock().unwrap().push(*goal_rad);
        Ok(())
    }
    fn read_present_rad(&mut self) -> Result<MotorAngles, MotorError> {
        Ok(*self.goals.lock().unwrap().last().unwrap())
    }
    fn read_status(&mut self) -> Result<[ServoStatus; 4], MotorError> {
        Ok(IDS.map(|id| ServoStatus {
            id,
            current_raw: 0,
            velocity_raw: 0,
            input_voltage_v: 12.0,
            temperature_c: 30,
            hardware_error: 0,
        }))
    }
    fn make_safe(&mut self) -> Result<(), MotorError> {
        self.safe_calls.fetch_add(1, Ordering::SeqCst);
        Ok(())
    }
}

/// A driver on `bus` whose commands stay valid for 5 s.
fn spawn_on(bus: PanickingBus, sink: impl Sink<MotorEvent>) -> MotorDriver {
    let config = MotorDriverConfig {
        command_timeout_ms: 5_000,
        ..MotorDriverConfig::default()
    };
    MotorDriver::spawn(bus, config, sink).unwrap()
}

#[test]
fn a_panic_in_the_driver_thread_still_makes_the_bus_safe() {
    let panic_on_write = Arc::new(AtomicBool::new(false));
    let safe_calls = Arc::new(AtomicU32::new(0));
    let bus = PanickingBus {
        panic_on_write: Arc::clone(&panic_on_write),
        safe_calls: Arc::clone(&safe_calls),
        goals: Arc::new(Mutex::new(Vec::new())),
    };
    let (tx, rx) = sync_channel(16);
    let driver = spawn_on(bus, tx);
    driver.try_goal([0.3, 0.6]).unwrap();
    let s = next_state(&rx);
    assert_eq!(s.motor_present_rad.unwrap(), [0.6, -0.6, 0.3, -0.3]);
    panic_on_write.store(true, Ordering::SeqCst);
    driver.try_goal([0.3, 0.6]).unwrap();
    let StopReason::Fault(fault) = wait_stopped(&rx) else {
        panic!("expected a fault")
    };
    assert_eq!(fault.kind, FaultKind::Panic);
    assert!(fault.made_safe);
    assert_eq!(safe_calls.load(Ordering::SeqCst), 1);
    assert!(matches!(driver.shutdown(), StopReason::Fault(f) if f.kind == FaultKind::Panic));
}

#[test]
fn the_driver_acts_on_the_newest_goal_when_commands_queue_up() {
    let safe_calls = Arc::new(AtomicU32::new(0));
    let goals = Arc::new(Mutex::new(Vec::new()));
    let bus = PanickingBus {
        panic_on_write: Arc::new(AtomicBool::new(false)),
        safe_calls: Arc::clone(&safe_calls),
        goals: Arc::clone(&goals),
    };
    // Hold the first cycle back by filling the queue before the thread reads it: a sink that
    // blocks the first delivery until all goals are queued.
    let gate = Arc::new(std::sync::Barrier::new(2));
    let gate_in_sink = Arc::clone(&gate);
    let mut first = true;
    let sink = softbci_hardware::sink::FnSink(move |_e: MotorEvent| {
        if first {
            first = false;
            gate_in_sink.wait();
        }
        softbci_hardware::sink::Delivery::Delivered
    });
    let driver = spawn_on(bus, sink);
    driver.try_goal([0.1, 0.1]).unwrap();
    std::thread::sleep(Duration::from_millis(50));
    driver.try_goal([0.2, 0.2]).unwrap();
    driver.try_goal([0.3, 0.3]).unwrap();
    gate.wait();
    std::thread::sleep(Duration::from_millis(50));
    let written = goals.lock().unwrap().clone();
    assert_eq!(written.len(), 2, "{written:?}");
    assert_eq!(written[1], [0.3, -0.3, 0.3, -0.3]);
    assert_eq!(driver.shutdown(), StopReason::Shutdown);
    assert_eq!(safe_calls.load(Ordering::SeqCst), 1);
}

#[test]
fn the_stop_event_reaches_a_busy_sink() {
    let (emu, port) = emulator();
    // Room for one event only, and nobody reading yet.
    let (tx, rx) = sync_channel(1);
    let (driver, _) = spawn_dynamixel_on_port(port, &config(), tx).unwrap();
    driver.try_goal([0.2, 0.2]).unwrap();
    std::thread::sleep(Duration::from_millis(50));
    driver.estop();
    std::thread::sleep(Duration::from_millis(30));
    assert!(matches!(
        rx.recv_timeout(Duration::from_secs(1)).unwrap(),
        MotorEvent::State(_)
    ));
    assert_eq!(
        rx.recv_timeout(Duration::from_secs(1)).unwrap(),
        MotorEvent::Stopped(StopReason::EStop),
        "the final event is retried, not dropped"
    );
    assert!(IDS.iter().all(|id| emu.torque_enabled(*id) == Some(false)));
}
