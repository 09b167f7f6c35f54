//! Mechanism topology and the calibration index (seed 000, section 3). To be written.
