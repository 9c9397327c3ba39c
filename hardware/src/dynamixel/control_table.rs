//! Control-table addresses used by softbci (X-series and MX protocol-2.0 firmware share them).
//!
//! Only the registers the driver and the emulator touch are named. Sizes are in bytes; values are
//! little-endian. EEPROM addresses (below [`TORQUE_ENABLE`]) can be written only with torque off.

/// Model number (2 bytes, read-only). MX-28(2.0) reports 30, XM430-W350 1020.
pub const MODEL_NUMBER: u16 = 0;
/// Firmware version (1 byte, read-only).
pub const FIRMWARE_VERSION: u16 = 6;
/// Servo id (1 byte, EEPROM).
pub const ID: u16 = 7;
/// Baud-rate index (1 byte, EEPROM).
pub const BAUD_RATE: u16 = 8;
/// Return delay time, units of 2 µs (1 byte, EEPROM).
pub const RETURN_DELAY_TIME: u16 = 9;
/// Operating mode (1 byte, EEPROM): 4 = extended position (multi-turn).
pub const OPERATING_MODE: u16 = 11;
/// Shutdown conditions bit mask (1 byte, EEPROM).
pub const SHUTDOWN: u16 = 63;
/// Torque enable (1 byte): 1 = on. First RAM address.
pub const TORQUE_ENABLE: u16 = 64;
/// LED (1 byte).
pub const LED: u16 = 65;
/// Status return level (1 byte).
pub const STATUS_RETURN_LEVEL: u16 = 68;
/// Hardware error status bit mask (1 byte, read-only).
pub const HARDWARE_ERROR_STATUS: u16 = 70;
/// Bus watchdog (1 byte, signed): 0 off/clear, 1–127 timeout in units of 20 ms, −1 tripped.
pub const BUS_WATCHDOG: u16 = 98;
/// Goal position, ticks (4 bytes, signed).
pub const GOAL_POSITION: u16 = 116;
/// Moving flag (1 byte, read-only).
pub const MOVING: u16 = 122;
/// Present current (X-series, units of ~2.69 mA) or present load (MX-28, 0.1 %) (2 bytes, signed).
pub const PRESENT_CURRENT: u16 = 126;
/// Present velocity, units of 0.229 rpm (4 bytes, signed).
pub const PRESENT_VELOCITY: u16 = 128;
/// Present position, ticks (4 bytes, signed).
pub const PRESENT_POSITION: u16 = 132;
/// Present input voltage, units of 0.1 V (2 bytes).
pub const PRESENT_INPUT_VOLTAGE: u16 = 144;
/// Present temperature, °C (1 byte).
pub const PRESENT_TEMPERATURE: u16 = 146;
/// Bytes in the emulated control table (up to and including Present Temperature).
pub const TABLE_LEN: usize = 147;

/// Operating-mode value for extended position (multi-turn) control.
pub const MODE_EXTENDED_POSITION: u8 = 4;
/// Goal-position range in extended position mode, ticks.
pub const EXTENDED_POSITION_LIMIT: i32 = 1_048_575;
/// Encoder ticks per π radians (4096 per revolution).
pub const TICKS_PER_PI: f64 = 2048.0;
/// Ticks per revolution.
pub const TICKS_PER_REV: i64 = 4096;
/// Bus-watchdog register unit.
pub const BUS_WATCHDOG_UNIT_MS: u32 = 20;

/// Status block read at the lower status rate: Present Current … Present Temperature.
pub const STATUS_BLOCK_START: u16 = PRESENT_CURRENT;
/// Length of the status block, bytes.
pub const STATUS_BLOCK_LEN: u16 = PRESENT_TEMPERATURE - PRESENT_CURRENT + 1;

/// Names of the Hardware Error Status bits, for messages.
pub fn hardware_error_names(bits: u8) -> Vec<&'static str> {
    const NAMES: [(u8, &str); 5] = [
        (0x01, "input voltage"),
        (0x04, "overheating"),
        (0x08, "motor encoder"),
        (0x10, "electrical shock"),
        (0x20, "overload"),
    ];
    let mut names: Vec<&'static str> = NAMES
        .iter()
        .filter(|(bit, _)| bits & bit != 0)
        .map(|(_, n)| *n)
        .collect();
    if bits & !0x3D != 0 {
        names.push("unknown bit");
    }
    names
}
