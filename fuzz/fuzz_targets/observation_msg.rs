//! An `ObservationMsg`'s bytes, as a subscriber finds them in shared
//! memory, → the core's observation → its validation: never a panic, and a
//! valid observation crosses back into a message unchanged.
#![no_main]

use ctrail_core::validate::validate_reward;
use ctrail_ipc::ObservationMsg;
use libfuzzer_sys::fuzz_target;

const SIZE: usize = std::mem::size_of::<ObservationMsg>();

fuzz_target!(|data: &[u8]| {
    let Some(bytes) = data.first_chunk::<SIZE>() else {
        return;
    };
    // SAFETY: `ObservationMsg` is `#[repr(C)]` plain data of integers and
    // floats only (iceoryx2's `ZeroCopySend`), for which every bit pattern
    // is a valid value; `read_unaligned` copies it out of the byte buffer
    // whatever its alignment, as a subscriber reads shared memory.
    let msg: ObservationMsg = unsafe { std::ptr::read_unaligned(bytes.as_ptr().cast()) };
    let Ok(observation) = msg.observation() else {
        return;
    };
    let valid = observation.validate().is_ok();
    if let Ok(Some(reward)) = msg.previous_reward() {
        let in_range = (0.0..=1.0).contains(&reward);
        assert_eq!(validate_reward(reward).is_ok(), in_range);
    }
    if valid {
        let again = ObservationMsg::new(&observation, msg.timestamp_ns, None);
        assert_eq!(again.observation().ok().as_ref(), Some(&observation));
    }
});
