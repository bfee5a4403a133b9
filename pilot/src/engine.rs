//! Which inference engine runs the models, and the platform record of what it computed on.
//!
//! Two engines: `exact` (the default), the toolkit's fixed-order engine (`exact-onnx`), whose
//! estimates are the same bits on every CPU; and `onnxruntime`, ONNX Runtime 1.31 through `ort`,
//! faster on CPUs with FMA, whose bits depend on the kernels its MLAS library selects for the
//! CPU (AVX-512, AVX2/FMA, AVX, SSE). Every flight records which one computed its estimates
//! ([`Engine::platform`], `cbl.pilot`'s `inference.*` keys).

use flightlog::metadata::InferenceInfo;

use crate::Result;
use crate::runtime::Runtime;

/// An engine by name, as chosen on the command line.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Hash)]
pub enum EngineKind {
    /// The fixed-order engine: the same bits on every CPU.
    #[default]
    Exact,
    /// ONNX Runtime: bits that depend on the CPU's kernel path.
    OnnxRuntime,
}

impl EngineKind {
    /// Its name on the command line (`exact`, `onnxruntime`).
    pub fn name(self) -> &'static str {
        match self {
            EngineKind::Exact => "exact",
            EngineKind::OnnxRuntime => "onnxruntime",
        }
    }

    /// The kind that made a recorded platform (`inference.engine`), if known.
    pub fn of_recorded(info: &InferenceInfo) -> Option<EngineKind> {
        match info.engine.as_str() {
            exact_onnx::ENGINE_NAME => Some(EngineKind::Exact),
            "onnxruntime" => Some(EngineKind::OnnxRuntime),
            _ => None,
        }
    }
}

impl std::str::FromStr for EngineKind {
    type Err = String;

    fn from_str(s: &str) -> Result<Self, String> {
        match s {
            "exact" | "cbl-exact" => Ok(EngineKind::Exact),
            "onnxruntime" | "ort" => Ok(EngineKind::OnnxRuntime),
            other => Err(format!(
                "unknown inference engine {other:?} (exact or onnxruntime)"
            )),
        }
    }
}

impl std::fmt::Display for EngineKind {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(self.name())
    }
}

/// An engine ready to load models.
#[derive(Debug, Clone, Copy)]
pub enum Engine {
    /// The fixed-order engine (nothing to load).
    Exact,
    /// ONNX Runtime, loaded.
    OnnxRuntime(&'static Runtime),
}

impl Engine {
    /// The engine of `kind`: for ONNX Runtime, the library is found and loaded here.
    pub fn open(kind: EngineKind) -> Result<Engine> {
        Ok(match kind {
            EngineKind::Exact => Engine::Exact,
            EngineKind::OnnxRuntime => Engine::OnnxRuntime(Runtime::get()?),
        })
    }

    /// Which engine it is.
    pub fn kind(&self) -> EngineKind {
        match self {
            Engine::Exact => EngineKind::Exact,
            Engine::OnnxRuntime(_) => EngineKind::OnnxRuntime,
        }
    }

    /// The ONNX Runtime version, or "" for the exact engine.
    pub fn onnxruntime_version(&self) -> &str {
        match self {
            Engine::Exact => "",
            Engine::OnnxRuntime(runtime) => runtime.version(),
        }
    }

    /// The platform its estimates are computed on, here (one thread per model, as the pilot
    /// runs them): only what their bits depend on, so deterministic files (virtual flights,
    /// replays) stay the same bytes on every host whose estimates are the same bits. `cpu` is
    /// left empty; [`Engine::platform_with_host`] fills it.
    pub fn platform(&self) -> InferenceInfo {
        platform_of(
            self.kind(),
            match self {
                Engine::Exact => "",
                Engine::OnnxRuntime(runtime) => runtime.version(),
            },
        )
    }
}

/// The platform an engine of `kind` computes on, here, without loading anything: ONNX Runtime
/// as the version this build is made for ([`crate::ONNXRUNTIME_VERSION`]).
pub fn platform_here(kind: EngineKind) -> InferenceInfo {
    platform_of(kind, crate::ONNXRUNTIME_VERSION)
}

impl Engine {
    /// [`Engine::platform`] with this host's CPU and the kernel path that runs (for measured
    /// flights and messages; it makes a file depend on the host).
    pub fn platform_with_host(&self) -> InferenceInfo {
        let mut info = self.platform();
        info.cpu = match self {
            Engine::Exact => format!(
                "{}; exact engine on its {} kernels",
                cpu_description(),
                exact_onnx::KernelPath::detect().name()
            ),
            Engine::OnnxRuntime(_) => cpu_description(),
        };
        info
    }
}

fn platform_of(kind: EngineKind, onnxruntime_version: &str) -> InferenceInfo {
    let threads = 1;
    match kind {
        EngineKind::Exact => InferenceInfo {
            engine: exact_onnx::ENGINE_NAME.into(),
            version: exact_onnx::ARITHMETIC_VERSION.to_string(),
            // Its bits depend on no kernel path (which one ran is a matter of speed).
            kernels: "any".into(),
            threads,
            cpu: String::new(),
            bits: format!(
                "{}/{}",
                exact_onnx::ENGINE_NAME,
                exact_onnx::ARITHMETIC_VERSION
            ),
        },
        EngineKind::OnnxRuntime => {
            let kernels = mlas_kernels();
            InferenceInfo {
                engine: "onnxruntime".into(),
                version: onnxruntime_version.into(),
                bits: format!("onnxruntime/{onnxruntime_version}/{kernels}/threads={threads}"),
                kernels,
                threads,
                cpu: String::new(),
            }
        }
    }
}

/// The float32 kernel family ONNX Runtime's MLAS selects on this CPU, as its platform
/// initialisation does (`onnxruntime/core/mlas/lib/platform.cpp`): AVX-512F where the CPU and
/// the OS have it, else FMA3 with AVX2, else AVX, else SSE2; on aarch64 its NEON kernels.
pub fn mlas_kernels() -> String {
    #[cfg(target_arch = "x86_64")]
    {
        use std::arch::is_x86_feature_detected as has;
        let family = if has!("avx512f") {
            "avx512f"
        } else if has!("avx2") && has!("fma") {
            "fma3"
        } else if has!("avx") {
            "avx"
        } else {
            "sse2"
        };
        format!("x86_64-{family}")
    }
    #[cfg(not(target_arch = "x86_64"))]
    {
        std::env::consts::ARCH.to_string()
    }
}

/// The CPU for people: `AMD EPYC (x86_64: sse4.2 avx avx2 fma)`.
pub fn cpu_description() -> String {
    let name = std::fs::read_to_string("/proc/cpuinfo")
        .ok()
        .and_then(|text| {
            text.lines()
                .find(|l| l.starts_with("model name") || l.starts_with("Model"))
                .and_then(|l| l.split_once(':'))
                .map(|(_, v)| v.trim().to_string())
        })
        .unwrap_or_else(|| "unknown CPU".into());
    let mut features: Vec<&str> = Vec::new();
    #[cfg(target_arch = "x86_64")]
    {
        use std::arch::is_x86_feature_detected as has;
        let known = [
            ("sse4.2", has!("sse4.2")),
            ("avx", has!("avx")),
            ("avx2", has!("avx2")),
            ("fma", has!("fma")),
            ("avx512f", has!("avx512f")),
            ("avx512bw", has!("avx512bw")),
            ("avx512vl", has!("avx512vl")),
        ];
        features.extend(known.iter().filter(|(_, on)| *on).map(|(n, _)| *n));
    }
    format!(
        "{name} ({}: {})",
        std::env::consts::ARCH,
        if features.is_empty() {
            "baseline".to_string()
        } else {
            features.join(" ")
        }
    )
}
