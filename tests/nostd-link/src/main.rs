//! A `#![no_std]` `#![no_main]` program over ctrail-core, linked for the
//! host with no allocator, no libc and no start files. It runs the paper's
//! worked scene through the core and exits 0 when every result is as SPEC
//! says, with a distinct code per failed check. The `unsafe` here is the
//! bare-metal glue (syscalls, mem functions); the core itself forbids it.
//!
//! It is also the host's proof that nothing it calls can panic: the panic
//! handler calls a symbol nothing defines, so the binary links only when
//! the linker finds no panic path in what `_start` reaches (`.ci/nostd-link.sh`
//! checks that the `control-panic` feature, one reachable panic, fails to
//! link). Hence no float formatting either (its digits code holds panics):
//! `C_t` is printed as its bits.
#![no_std]
#![no_main]

use core::fmt::Write;
use ctrail_core::config::Profile;
use ctrail_core::parse::{ParseConfig, Reply, parse_reply};
use ctrail_core::policy::{
    ActionVotes, DirichletPolicy, PolicyConfig, action_prior, dirichlet_target,
};
use ctrail_core::relation::{Pose, RelationConfig, relation};
use ctrail_core::rng::Pcg32;
use ctrail_core::trust::{
    self, FreshTrust, RelationVotes, TrustConfig, TrustPair, TrustTable, UpdateMode,
};
use ctrail_core::{Action, ActionSet, Relation};
use rand_core::SeedableRng;

const REPLY: &[u8] = b"Action: Turn-Left\nRelation: [(659, 992, RightAhead), (659, 712, Ahead)]";

fn run() -> Result<f32, i32> {
    let oracle = RelationConfig::default();
    let ego = Pose {
        x: 408.13,
        y: 0.0,
        heading: 0.0,
    };
    if relation(ego, 422.72, 4.0, &oracle) != Ok(Relation::RightAhead) {
        return Err(2);
    }
    if relation(ego, 442.23, 0.0, &oracle) != Ok(Relation::Ahead) {
        return Err(3);
    }
    let reply: Reply =
        parse_reply(REPLY, 659, &[992, 712], &ParseConfig::default()).map_err(|_| 4)?;
    if reply.action != Ok(Action::LaneLeft) || !reply.is_clean() {
        return Err(5);
    }
    let config = TrustConfig::default();
    let mut votes = RelationVotes::default();
    votes.add(reply.relation_of(992).ok_or(6)?);
    let c992 = trust::commonsense_trust(&votes, 1, &config).map_err(|_| 7)?;
    let mut table: TrustTable = TrustTable::new();
    let fresh = [FreshTrust {
        id: 992,
        trust: TrustPair {
            llm: c992,
            kin: 1.0,
        },
    }];
    table
        .update(&fresh, 1.0, UpdateMode::Adaptive, &config)
        .map_err(|_| 8)?;
    let c0i = table
        .relation_trust(992, &config)
        .ok_or(9)?
        .map_err(|_| 9)?;
    let c_t = trust::scalar_trust(&[c0i], 1.0, &config).map_err(|_| 10)?;

    let policy_config = PolicyConfig::default();
    let mut actions = ActionVotes::default();
    actions.add(Action::LaneLeft);
    let prior = action_prior(&actions, 1, ActionSet::ALL, &policy_config).map_err(|_| 11)?;
    let target = dirichlet_target(&prior, c_t, &policy_config).map_err(|_| 12)?;
    let mut policy = DirichletPolicy::new();
    policy
        .update(&target, true, &policy_config)
        .map_err(|_| 13)?;
    let pi = policy.pi(
        &mut Pcg32::seed_from_u64(7),
        &PolicyConfig::for_profile(Profile::Paper),
    );
    let sum: f32 = pi.iter().sum();
    if !(0.999..=1.001).contains(&sum) {
        return Err(14);
    }
    #[cfg(feature = "control-panic")]
    {
        // One reachable panic: the link must fail (the control of .ci/nostd-link.sh).
        let slots = [c_t; 2];
        return Ok(slots[core::hint::black_box(2usize)]);
    }
    #[cfg(not(feature = "control-panic"))]
    Ok(c_t)
}

struct Stdout;

impl Write for Stdout {
    fn write_str(&mut self, s: &str) -> core::fmt::Result {
        sys::write(1, s.as_bytes());
        Ok(())
    }
}

/// The entry point: the kernel leaves the stack 16-byte aligned, while a
/// called function expects it 8 off, so align and call.
#[unsafe(naked)]
#[unsafe(no_mangle)]
pub unsafe extern "C" fn _start() -> ! {
    core::arch::naked_asm!("xor ebp, ebp", "and rsp, -16", "call {main}", "ud2", main = sym start_rust)
}

extern "C" fn start_rust() -> ! {
    let code = match run() {
        Ok(c_t) => {
            let _ = writeln!(
                Stdout,
                "ctrail-core linked bare (no std, no alloc, no libc, no reachable panic): C_t bits {:#010x}",
                c_t.to_bits()
            );
            0
        }
        Err(code) => {
            let _ = writeln!(Stdout, "ctrail-core bare check {code} failed");
            code
        }
    };
    sys::exit(code)
}

/// Calls a symbol nothing defines: a reachable panic fails the link.
#[panic_handler]
fn panic(_: &core::panic::PanicInfo) -> ! {
    unsafe extern "C" {
        /// Defined nowhere: a reference to it is a reachable panic.
        fn ctrail_panic_is_reachable() -> !;
    }
    // SAFETY: never runs; a program with a path here does not link.
    unsafe { ctrail_panic_is_reachable() }
}

/// The personality routine the precompiled `core` refers to; never called
/// with `panic = "abort"`.
#[unsafe(no_mangle)]
pub extern "C" fn rust_eh_personality() {}

mod sys {
    use core::arch::asm;

    pub fn write(fd: usize, bytes: &[u8]) {
        // SAFETY: write(2) reads `len` bytes from a valid slice.
        unsafe {
            asm!("syscall", inlateout("rax") 1usize => _, in("rdi") fd, in("rsi") bytes.as_ptr(),
                 in("rdx") bytes.len(), lateout("rcx") _, lateout("r11") _, options(nostack));
        }
    }

    pub fn exit(code: i32) -> ! {
        // SAFETY: exit_group(2) does not return.
        unsafe {
            asm!("syscall", in("rax") 231usize, in("rdi") code as isize, options(noreturn, nostack));
        }
    }
}

/// The memory functions LLVM emits calls to, which libc would provide.
/// Volatile accesses stop LLVM from turning the loops back into calls.
mod mem {
    #[unsafe(no_mangle)]
    pub unsafe extern "C" fn memcpy(dst: *mut u8, src: *const u8, n: usize) -> *mut u8 {
        for i in 0..n {
            // SAFETY: the caller passes valid, non-overlapping regions of n bytes.
            unsafe { dst.add(i).write_volatile(src.add(i).read_volatile()) };
        }
        dst
    }

    #[unsafe(no_mangle)]
    pub unsafe extern "C" fn memmove(dst: *mut u8, src: *const u8, n: usize) -> *mut u8 {
        if (dst as usize) <= (src as usize) {
            for i in 0..n {
                // SAFETY: valid regions of n bytes; forward copy is safe when dst <= src.
                unsafe { dst.add(i).write_volatile(src.add(i).read_volatile()) };
            }
        } else {
            for i in (0..n).rev() {
                // SAFETY: valid regions of n bytes; backward copy is safe when dst > src.
                unsafe { dst.add(i).write_volatile(src.add(i).read_volatile()) };
            }
        }
        dst
    }

    #[unsafe(no_mangle)]
    pub unsafe extern "C" fn memset(dst: *mut u8, value: i32, n: usize) -> *mut u8 {
        for i in 0..n {
            // SAFETY: the caller passes a valid region of n bytes.
            unsafe { dst.add(i).write_volatile(value as u8) };
        }
        dst
    }

    #[unsafe(no_mangle)]
    pub unsafe extern "C" fn memcmp(a: *const u8, b: *const u8, n: usize) -> i32 {
        for i in 0..n {
            // SAFETY: the caller passes valid regions of n bytes.
            let (x, y) = unsafe { (a.add(i).read_volatile(), b.add(i).read_volatile()) };
            if x != y {
                return i32::from(x) - i32::from(y);
            }
        }
        0
    }

    #[unsafe(no_mangle)]
    pub unsafe extern "C" fn bcmp(a: *const u8, b: *const u8, n: usize) -> i32 {
        // SAFETY: same contract as memcmp.
        unsafe { memcmp(a, b, n) }
    }
}
