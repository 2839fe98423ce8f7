//! The ATI F/T CAN OEM board's status word (ATI document 9610-05-1030), carried
//! with every gauge sample from the sensor to the PC.

use serde::{Deserialize, Serialize};

/// The 16-bit status word of a gauge answer, as a typed set of flags.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Hash, Serialize, Deserialize)]
pub struct Status(pub u16);

impl Status {
    /// Bit 0: the board's watchdog reset it.
    pub const WATCHDOG_RESET: Status = Status(1 << 0);
    /// Bit 1: DAC/ADC reading too high.
    pub const ADC_HIGH: Status = Status(1 << 1);
    /// Bit 2: DAC/ADC reading too low.
    pub const ADC_LOW: Status = Status(1 << 2);
    /// Bit 3: artificial analog ground out of range.
    pub const ANALOG_GROUND: Status = Status(1 << 3);
    /// Bit 4: supply voltage too high.
    pub const SUPPLY_HIGH: Status = Status(1 << 4);
    /// Bit 5: supply voltage too low.
    pub const SUPPLY_LOW: Status = Status(1 << 5);
    /// Bit 6: the active calibration is bad.
    pub const BAD_CALIBRATION: Status = Status(1 << 6);
    /// Bit 7: EEPROM failure.
    pub const EEPROM_FAILURE: Status = Status(1 << 7);
    /// Bit 8: invalid configuration.
    pub const INVALID_CONFIGURATION: Status = Status(1 << 8);
    /// Bit 11: sensor temperature too high.
    pub const TEMPERATURE_HIGH: Status = Status(1 << 11);
    /// Bit 12: sensor temperature too low.
    pub const TEMPERATURE_LOW: Status = Status(1 << 12);
    /// Bit 14: CAN bus error.
    pub const CAN_BUS_ERROR: Status = Status(1 << 14);
    /// Bit 15: any error (the summary bit).
    pub const ANY_ERROR: Status = Status(1 << 15);

    /// Every flag with its name, for reports.
    pub const NAMED: [(Status, &'static str); 13] = [
        (Self::WATCHDOG_RESET, "watchdog reset"),
        (Self::ADC_HIGH, "ADC high"),
        (Self::ADC_LOW, "ADC low"),
        (Self::ANALOG_GROUND, "analog ground"),
        (Self::SUPPLY_HIGH, "supply high"),
        (Self::SUPPLY_LOW, "supply low"),
        (Self::BAD_CALIBRATION, "bad calibration"),
        (Self::EEPROM_FAILURE, "EEPROM failure"),
        (Self::INVALID_CONFIGURATION, "invalid configuration"),
        (Self::TEMPERATURE_HIGH, "temperature high"),
        (Self::TEMPERATURE_LOW, "temperature low"),
        (Self::CAN_BUS_ERROR, "CAN bus error"),
        (Self::ANY_ERROR, "error"),
    ];

    /// True when every flag of `other` is set here.
    pub fn contains(self, other: Status) -> bool {
        self.0 & other.0 == other.0
    }

    /// True when the sample must not be trusted: any error flag is set. The
    /// watchdog-reset flag alone reports a past event and is not an error.
    pub fn is_error(self) -> bool {
        self.0 & !Self::WATCHDOG_RESET.0 != 0
    }
}
