//! The floating-point environment the engine's bits assume: IEEE-754 defaults, round to
//! nearest even, subnormal numbers kept (no flush-to-zero, no denormals-are-zero). A library
//! in the same process (a BLAS, an audio or graphics driver, code built with `-ffast-math`)
//! can change it for a thread; the engine checks it on entry to every run and refuses to
//! compute other bits.

use crate::{Error, Result};

/// The control register's value when it is not the default, with what is wrong.
pub fn check() -> Result<()> {
    match problem() {
        None => Ok(()),
        Some(what) => Err(Error::Environment(what)),
    }
}

#[cfg(target_arch = "x86_64")]
fn problem() -> Option<String> {
    let mut csr: u32 = 0;
    // SAFETY: stmxcsr only stores the SSE control and status register to the given address.
    unsafe {
        std::arch::asm!("stmxcsr [{}]", in(reg) &mut csr, options(nostack, preserves_flags));
    }
    let mut wrong = Vec::new();
    if csr & (1 << 15) != 0 {
        wrong.push("flush-to-zero on");
    }
    if csr & (1 << 6) != 0 {
        wrong.push("denormals-are-zero on");
    }
    match (csr >> 13) & 3 {
        0 => {}
        1 => wrong.push("rounding toward −∞"),
        2 => wrong.push("rounding toward +∞"),
        _ => wrong.push("rounding toward zero"),
    }
    (!wrong.is_empty()).then(|| format!("{} (MXCSR {csr:#06x})", wrong.join(", ")))
}

#[cfg(target_arch = "aarch64")]
fn problem() -> Option<String> {
    let fpcr: u64;
    // SAFETY: reading FPCR has no side effect.
    unsafe {
        std::arch::asm!("mrs {}, fpcr", out(reg) fpcr, options(nomem, nostack, preserves_flags));
    }
    let mut wrong = Vec::new();
    if fpcr & (1 << 24) != 0 {
        wrong.push("flush-to-zero on");
    }
    if fpcr & (1 << 19) != 0 {
        wrong.push("half-precision flush-to-zero on");
    }
    match (fpcr >> 22) & 3 {
        0 => {}
        1 => wrong.push("rounding toward +∞"),
        2 => wrong.push("rounding toward −∞"),
        _ => wrong.push("rounding toward zero"),
    }
    (!wrong.is_empty()).then(|| format!("{} (FPCR {fpcr:#x})", wrong.join(", ")))
}

#[cfg(not(any(target_arch = "x86_64", target_arch = "aarch64")))]
fn problem() -> Option<String> {
    None
}

#[cfg(all(test, target_arch = "x86_64"))]
mod tests {
    /// Sets MXCSR for the current thread.
    fn set(csr: u32) {
        // SAFETY: the tests change this thread's SSE control register and restore it.
        unsafe {
            std::arch::asm!("ldmxcsr [{}]", in(reg) &csr, options(nostack, preserves_flags));
        }
    }

    #[test]
    fn a_changed_environment_is_refused_and_named() {
        let default = 0x1f80;
        assert!(super::check().is_ok());
        for (csr, what) in [
            (default | 1 << 15, "flush-to-zero"),
            (default | 1 << 6, "denormals-are-zero"),
            (default | 3 << 13, "toward zero"),
        ] {
            set(csr);
            let e = super::check();
            // Restore before asserting (a panic would leave the thread changed).
            set(default);
            let e = e.unwrap_err().to_string();
            assert!(e.contains(what), "{e}");
        }
        assert!(super::check().is_ok());
        // A network refuses to run in it.
        let model = crate::Model::decode(&crate::testing::tiny_model()).unwrap();
        let mut net = model
            .compile(&[1, 3, 4, 4], crate::KernelPath::Portable)
            .unwrap();
        set(default | 1 << 15);
        let refused = net.run(&[0.5; 48]);
        set(default);
        assert!(
            matches!(refused, Err(crate::Error::Environment(_))),
            "{refused:?}"
        );
        assert!(net.run(&[0.5; 48]).is_ok());
    }
}
