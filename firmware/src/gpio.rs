//! GPIO: the status LED and the per-frame sync pulse, generic over `embedded-hal` 1.0.
//!
//! Drivers own their pins and wrap pin errors in [`GpioError<E>`]; they never block
//! except [`SyncPulse::pulse`], which holds the line high for the configured width with
//! the given `DelayNs`. On the board the pins are `linux-embedded-hal` `CdevPin`s; in
//! tests they are `embedded-hal-mock` pins.
#![allow(dead_code)] // SyncPulse and the release() accessors are for board integrations.

use embedded_hal::delay::DelayNs;
use embedded_hal::digital::OutputPin;

/// What the LED shows.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum LedState {
    /// Poses are flowing: steady on.
    Tracking,
    /// No camera (unplugged, reopening): blink at 1 Hz (500 ms on, 500 ms off).
    NoCamera,
    /// Unrecoverable error: blink at 4 Hz (125 ms on, 125 ms off).
    Error,
    /// Stopped: off.
    Off,
}

impl LedState {
    /// Whether the LED is lit at `now_ms` (ms since an arbitrary epoch).
    pub fn lit_at(self, now_ms: u64) -> bool {
        match self {
            LedState::Tracking => true,
            LedState::Off => false,
            LedState::NoCamera => (now_ms / 500) % 2 == 0,
            LedState::Error => (now_ms / 125) % 2 == 0,
        }
    }
}

/// A pin error, carried with which signal failed.
#[derive(Debug, PartialEq, Eq)]
pub enum GpioError<E> {
    Led(E),
    Sync(E),
}

impl<E: core::fmt::Debug> core::fmt::Display for GpioError<E> {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        match self {
            GpioError::Led(e) => write!(f, "status LED pin: {e:?}"),
            GpioError::Sync(e) => write!(f, "sync pulse pin: {e:?}"),
        }
    }
}

/// The status LED. Call [`StatusLed::update`] from the main loop; it writes the pin only
/// when its level changes.
pub struct StatusLed<P> {
    pin: P,
    state: LedState,
    level: Option<bool>,
}

impl<P: OutputPin> StatusLed<P> {
    pub fn new(pin: P) -> Self {
        StatusLed { pin, state: LedState::Off, level: None }
    }

    pub fn state(&self) -> LedState {
        self.state
    }

    /// Set the state and drive the pin for `now_ms`.
    pub fn update(&mut self, state: LedState, now_ms: u64) -> Result<(), GpioError<P::Error>> {
        self.state = state;
        let want = state.lit_at(now_ms);
        if self.level != Some(want) {
            if want {
                self.pin.set_high().map_err(GpioError::Led)?;
            } else {
                self.pin.set_low().map_err(GpioError::Led)?;
            }
            self.level = Some(want);
        }
        Ok(())
    }

    /// Give the pin back (left in its last level).
    pub fn release(self) -> P {
        self.pin
    }
}

/// A per-frame sync pulse: the line goes high for `width_us` when a pose is emitted, so
/// an external logic analyser or a second sensor can be aligned with the joints stream.
pub struct SyncPulse<P, D> {
    pin: P,
    delay: D,
    width_us: u32,
}

impl<P: OutputPin, D: DelayNs> SyncPulse<P, D> {
    pub fn new(pin: P, delay: D, width_us: u32) -> Self {
        SyncPulse { pin, delay, width_us }
    }

    /// One pulse. A zero width writes nothing.
    pub fn pulse(&mut self) -> Result<(), GpioError<P::Error>> {
        if self.width_us == 0 {
            return Ok(());
        }
        self.pin.set_high().map_err(GpioError::Sync)?;
        self.delay.delay_us(self.width_us);
        self.pin.set_low().map_err(GpioError::Sync)
    }

    pub fn release(self) -> (P, D) {
        (self.pin, self.delay)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use embedded_hal::digital::ErrorKind;
    use embedded_hal_mock::eh1::delay::NoopDelay;
    use embedded_hal_mock::eh1::digital::{Mock as PinMock, State, Transaction as T};
    use embedded_hal_mock::eh1::MockError;

    #[test]
    fn tracking_is_steady_and_writes_once() {
        let pin = PinMock::new(&[T::set(State::High)]);
        let mut led = StatusLed::new(pin);
        for t in (0..2000).step_by(50) {
            led.update(LedState::Tracking, t).unwrap();
        }
        led.release().done();
    }

    #[test]
    fn no_camera_blinks_at_one_hertz() {
        // 0 ms on, 500 off, 1000 on, 1500 off.
        let pin = PinMock::new(&[
            T::set(State::High),
            T::set(State::Low),
            T::set(State::High),
            T::set(State::Low),
        ]);
        let mut led = StatusLed::new(pin);
        for t in (0..2000).step_by(100) {
            led.update(LedState::NoCamera, t).unwrap();
        }
        led.release().done();
    }

    #[test]
    fn error_blinks_faster_than_no_camera() {
        let edges = |s: LedState| (0..1000u64).filter(|&t| s.lit_at(t) != s.lit_at(t + 1)).count();
        assert_eq!(edges(LedState::NoCamera), 2);
        assert_eq!(edges(LedState::Error), 8);
        assert_eq!(edges(LedState::Tracking), 0);
    }

    #[test]
    fn state_change_from_tracking_to_off() {
        let pin = PinMock::new(&[T::set(State::High), T::set(State::Low)]);
        let mut led = StatusLed::new(pin);
        led.update(LedState::Tracking, 0).unwrap();
        led.update(LedState::Off, 10).unwrap();
        led.update(LedState::Off, 20).unwrap();
        led.release().done();
    }

    #[test]
    fn sync_pulse_goes_high_then_low() {
        let pin = PinMock::new(&[T::set(State::High), T::set(State::Low)]);
        let mut s = SyncPulse::new(pin, NoopDelay::new(), 100);
        s.pulse().unwrap();
        let (mut pin, _) = s.release();
        pin.done();
    }

    #[test]
    fn pin_errors_are_wrapped() {
        let err = MockError::Io(std::io::ErrorKind::Other);
        let pin = PinMock::new(&[T::set(State::High).with_error(err.clone())]);
        let mut led = StatusLed::new(pin);
        let e = led.update(LedState::Tracking, 0).unwrap_err();
        assert!(matches!(e, GpioError::Led(_)));
        let _ = ErrorKind::Other;
        led.release().done();
    }
}
