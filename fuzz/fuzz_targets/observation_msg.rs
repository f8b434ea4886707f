//! An `ObservationMsg`'s bytes, as a subscriber finds them in shared
//! memory, → the core's observation → its validation: never a panic, a
//! reward read from a message is in [0, 1], and a valid observation
//! crosses back into a message unchanged.
#![no_main]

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
    let Ok((observation, reward)) = msg.read() else {
        return;
    };
    if let Some(r) = reward {
        assert!((0.0..=1.0).contains(&r), "a reward of {r} was read");
    }
    if observation.validate().is_ok() {
        let again = ObservationMsg::new(msg.episode, &observation, msg.timestamp_ns, reward)
            .expect("a read observation fits its message");
        assert_eq!(again.read().ok(), Some((observation, reward)));
    }
});
