//! The GEMM under the MLP engine, `C = op(A) · op(B) (+ C)` on row-major matrices.
//!
//! Two backends, chosen once per process ([`backend`]):
//! - **oneMKL** (`cblas_sgemm` / `cblas_dgemm` of `libmkl_rt`), loaded at run time from the
//!   `mkl` wheel on PyPI that `scripts/setup_mkl.sh` unpacks into `vendor/` — the same
//!   library PyTorch's CPU build calls. MKL dispatches to its AVX2 / AVX-512 / AVX10 kernels
//!   at run time, so one release binary runs on any x86-64 machine. It runs in its
//!   sequential layer; the rows (or columns) of `C` are split over the rayon pool, so one
//!   thread pool serves simulation and learning. Conditional numerical reproducibility is
//!   set to `AUTO`: the same inputs give the same bits run after run on one machine, whatever
//!   the alignment of the buffers.
//! - **`gemm`** (the pure-Rust crate, with its AVX-512 `x86-v4` kernels, also dispatched at run
//!   time), where MKL is absent, on CPUs other than Intel's (where oneMKL's kernels measured
//!   1.5–2× slower: [`choose`]), or where `IMFLOCO_GEMM=gemm` asks for it.
//!
//! - **bf16 on oneMKL** ([`Precision::Bf16`], an option, off by default): both operands rounded
//!   to bfloat16 (round to nearest even), products accumulated in f32 by
//!   `cblas_gemm_bf16bf16f32`, which runs on AMX tiles where the CPU has them (Sapphire Rapids
//!   and later) and on AVX512-BF16 or an emulation elsewhere. The master weights, the
//!   gradients and Adam stay f32 (mixed precision as in PyTorch's `torch.autocast(dtype=bfloat16)`).
//!
//! `IMFLOCO_GEMM=mkl|gemm|auto` forces a backend (`mkl` fails loudly where it cannot load);
//! `IMFLOCO_MKL_DIR` names the folder holding `libmkl_rt.so.3` (default: the `vendor/` folder
//! this build was made in, then the loader's search path). Results are bit-identical for one
//! backend, machine and thread count; they differ in the last bits between backends.

use serde::{Deserialize, Serialize};
use std::cell::RefCell;
use std::ops::Range;
use std::sync::OnceLock;

/// Which GEMM runs.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Backend {
    Mkl,
    Gemm,
}

impl Backend {
    pub fn name(self) -> &'static str {
        match self {
            Backend::Mkl => "oneMKL (sequential, rows split over the rayon pool)",
            Backend::Gemm => "gemm crate",
        }
    }

    /// A word or two, for records of where a run ran.
    pub fn short(self) -> &'static str {
        match self {
            Backend::Mkl => "oneMKL",
            Backend::Gemm => "gemm crate",
        }
    }
}

/// The number format of the GEMM's operands.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Precision {
    /// f32 operands and accumulation (the default).
    #[default]
    F32,
    /// bfloat16 operands, f32 accumulation (oneMKL's `cblas_gemm_bf16bf16f32`); f64 products
    /// stay f64.
    Bf16,
}

impl Precision {
    pub fn is_f32(&self) -> bool {
        *self == Precision::F32
    }
}

/// A CBLAS GEMM of MKL's LP64 interface with operands of type `A` and `C` of type `C`.
type Cblas<A, C> =
    unsafe extern "C" fn(i32, i32, i32, i32, i32, i32, C, *const A, i32, *const A, i32, C, *mut C, i32);

/// `cblas_gemm_bf16bf16f32`: bf16 (as `u16`) operands, f32 `C`.
type CblasGemmBf16 = Cblas<u16, f32>;

/// `cblas_?gemm`.
type CblasGemm<T> = Cblas<T, T>;

const CBLAS_ROW_MAJOR: i32 = 101;
const CBLAS_NO_TRANS: i32 = 111;
const CBLAS_TRANS: i32 = 112;
const MKL_THREADING_SEQUENTIAL: i32 = 1;
const MKL_INTERFACE_LP64: i32 = 0;
const MKL_CBWR_AUTO: i32 = 2;

#[doc(hidden)]
pub struct Mkl {
    sgemm: CblasGemm<f32>,
    dgemm: CblasGemm<f64>,
    /// Absent in MKL builds older than 2020.
    gemm_bf16: Option<CblasGemmBf16>,
    version: String,
    _lib: libloading::Library,
}

/// The folder `scripts/setup_mkl.sh` fills, as this build saw it.
const BUILD_MKL_DIR: Option<&str> = option_env!("IMFLOCO_MKL_DIR");

fn load_mkl() -> Result<Mkl, BackendError> {
    let dir = std::env::var("IMFLOCO_MKL_DIR").ok().or(BUILD_MKL_DIR.map(str::to_string));
    let mut candidates: Vec<std::ffi::OsString> = Vec::new();
    if let Some(d) = &dir {
        candidates.push(std::path::Path::new(d).join("libmkl_rt.so.3").into());
    }
    candidates.push("libmkl_rt.so.3".into());
    let mut errors = Vec::new();
    for path in candidates {
        // SAFETY: libmkl_rt's initialisers only set up its dispatcher.
        match unsafe { libloading::Library::new(&path) } {
            Ok(lib) => return init_mkl(lib),
            Err(e) => errors.push(format!("{}: {e}", path.to_string_lossy())),
        }
    }
    Err(BackendError::Unavailable(errors.join("; ")))
}

fn init_mkl(lib: libloading::Library) -> Result<Mkl, BackendError> {
    type SetInt = unsafe extern "C" fn(i32) -> i32;
    type Version = unsafe extern "C" fn(*mut std::os::raw::c_char, i32);
    // SAFETY: the symbols have these C signatures in mkl_service.h / mkl_cblas.h; the
    // threading and interface layers must be chosen before the first computational call.
    unsafe {
        let sym = |name: &[u8]| -> Result<*const (), BackendError> {
            lib.get::<*const ()>(name)
                .map(|s| *s)
                .map_err(|e| BackendError::Unavailable(format!("{}: {e}", String::from_utf8_lossy(name))))
        };
        let set_interface: SetInt = std::mem::transmute(sym(b"MKL_Set_Interface_Layer\0")?);
        let set_threading: SetInt = std::mem::transmute(sym(b"MKL_Set_Threading_Layer\0")?);
        let cbwr_set: SetInt = std::mem::transmute(sym(b"MKL_CBWR_Set\0")?);
        let version: Version = std::mem::transmute(sym(b"MKL_Get_Version_String\0")?);
        set_interface(MKL_INTERFACE_LP64);
        set_threading(MKL_THREADING_SEQUENTIAL);
        cbwr_set(MKL_CBWR_AUTO);
        let mut buf = vec![0 as std::os::raw::c_char; 256];
        version(buf.as_mut_ptr(), buf.len() as i32);
        let version = std::ffi::CStr::from_ptr(buf.as_ptr()).to_string_lossy().trim().to_string();
        Ok(Mkl {
            sgemm: std::mem::transmute::<*const (), CblasGemm<f32>>(sym(b"cblas_sgemm\0")?),
            dgemm: std::mem::transmute::<*const (), CblasGemm<f64>>(sym(b"cblas_dgemm\0")?),
            gemm_bf16: sym(b"cblas_gemm_bf16bf16f32\0")
                .ok()
                .map(|p| std::mem::transmute::<*const (), CblasGemmBf16>(p)),
            version,
            _lib: lib,
        })
    }
}

struct Chosen {
    backend: Backend,
    mkl: Option<Mkl>,
    /// The version in use, or why MKL is not in use.
    note: String,
    /// Set where `IMFLOCO_GEMM` asks for what cannot be had.
    error: Option<String>,
}

fn chosen() -> &'static Chosen {
    static CHOSEN: OnceLock<Chosen> = OnceLock::new();
    CHOSEN.get_or_init(|| {
        let want = std::env::var("IMFLOCO_GEMM").unwrap_or_default();
        let vendor = cpu_vendor();
        // `IMFLOCO_GEMM=gemm` asks for no oneMKL at all; otherwise it loads where it is there,
        // for bf16 products and `gemm_on`, whichever backend the f32 products take.
        let mkl = if want == "gemm" {
            Err(BackendError::Unavailable("IMFLOCO_GEMM=gemm".into()))
        } else {
            load_mkl()
        };
        match (choose(&want, &vendor), mkl) {
            (Err(error), _) => Chosen {
                backend: Backend::Gemm,
                mkl: None,
                note: "IMFLOCO_GEMM not understood".into(),
                error: Some(error),
            },
            (Ok((Backend::Mkl, _)), Ok(m)) => {
                Chosen { backend: Backend::Mkl, note: m.version.clone(), mkl: Some(m), error: None }
            }
            (Ok((Backend::Mkl, _)), Err(e)) => Chosen {
                backend: Backend::Gemm,
                mkl: None,
                note: format!("oneMKL not found ({e}); scripts/setup_mkl.sh installs it"),
                error: (want == "mkl").then(|| {
                    format!("IMFLOCO_GEMM=mkl, but oneMKL did not load: {e} (run scripts/setup_mkl.sh)")
                }),
            },
            (Ok((Backend::Gemm, why)), mkl) => {
                Chosen { backend: Backend::Gemm, mkl: mkl.ok(), note: why.to_string(), error: None }
            }
        }
    })
}

/// The backend `IMFLOCO_GEMM` (`want`) asks for on a CPU of `vendor` (CPUID's vendor string),
/// with the reason where it is the `gemm` crate. Unset or `auto`: oneMKL on Intel CPUs, the
/// `gemm` crate elsewhere, where oneMKL's kernels measured 1.5–2× slower than the crate's
/// (AMD EPYC, 2026-12-24; docs/learner_bench.md).
pub fn choose(want: &str, vendor: &str) -> Result<(Backend, &'static str), String> {
    match want {
        "mkl" => Ok((Backend::Mkl, "")),
        "gemm" => Ok((Backend::Gemm, "IMFLOCO_GEMM=gemm")),
        "" | "auto" if vendor == "GenuineIntel" => Ok((Backend::Mkl, "")),
        "" | "auto" => Ok((
            Backend::Gemm,
            "not an Intel CPU: oneMKL's kernels are slower here (docs/learner_bench.md); IMFLOCO_GEMM=mkl forces them",
        )),
        other => Err(format!("IMFLOCO_GEMM={other:?}: expected \"mkl\", \"gemm\" or \"auto\"")),
    }
}

/// The CPU's vendor string from CPUID leaf 0 ("GenuineIntel", "AuthenticAMD", …); empty off
/// x86-64.
pub fn cpu_vendor() -> String {
    #[cfg(target_arch = "x86_64")]
    {
        // SAFETY: CPUID leaf 0 exists on every x86-64 CPU.
        #[allow(unused_unsafe)]
        let r = unsafe { std::arch::x86_64::__cpuid(0) };
        let bytes: Vec<u8> = [r.ebx, r.edx, r.ecx].iter().flat_map(|v| v.to_le_bytes()).collect();
        String::from_utf8_lossy(&bytes).into_owned()
    }
    #[cfg(not(target_arch = "x86_64"))]
    String::new()
}

/// What the GEMM backend cannot do that was asked of it.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum BackendError {
    /// `IMFLOCO_GEMM` asks for a backend that cannot be had, or names none.
    #[error("{0}")]
    Unavailable(String),
    /// A number format this process's backend lacks (bf16 without oneMKL's bf16 GEMM).
    #[error("{0}")]
    Precision(String),
}

/// An error where `IMFLOCO_GEMM` asks for a backend that cannot be had (the engine then
/// runs on the `gemm` crate); programs call this before they start work.
pub fn check() -> Result<(), BackendError> {
    chosen().error.clone().map_or(Ok(()), |e| Err(BackendError::Unavailable(e)))
}

/// The backend of this process.
pub fn backend() -> Backend {
    chosen().backend
}

/// One line naming the backend and its version (or why MKL is not used).
pub fn describe() -> String {
    let c = chosen();
    format!("{} — {}", c.backend.name(), c.note)
}

/// Element types with a GEMM.
pub trait Scalar: Copy + Send + Sync + 'static {
    fn one() -> Self;
    fn zero() -> Self;
    fn add(self, other: Self) -> Self;
    #[doc(hidden)]
    fn cblas(mkl: &Mkl) -> CblasGemm<Self>;
    /// The slice as f32 where `Self` is f32 (the bf16 path's operands).
    fn as_f32(x: &[Self]) -> Option<&[f32]>;
    fn as_f32_mut(x: &mut [Self]) -> Option<&mut [f32]>;
}

macro_rules! scalar {
    ($t:ty, $gemm:ident, $as:expr, $as_mut:expr) => {
        impl Scalar for $t {
            fn one() -> Self {
                1.0
            }
            fn zero() -> Self {
                0.0
            }
            fn add(self, other: Self) -> Self {
                self + other
            }
            fn cblas(mkl: &Mkl) -> CblasGemm<Self> {
                mkl.$gemm
            }
            fn as_f32(x: &[Self]) -> Option<&[f32]> {
                $as(x)
            }
            fn as_f32_mut(x: &mut [Self]) -> Option<&mut [f32]> {
                $as_mut(x)
            }
        }
    };
}

scalar!(f32, sgemm, Some, Some);
scalar!(f64, dgemm, |_| None, |_| None);

/// A row-major operand: `data` with leading dimension `ld`, used as is or transposed.
#[derive(Clone, Copy)]
pub struct Op<'a, T> {
    pub data: &'a [T],
    pub ld: usize,
    pub trans: bool,
}

impl<'a, T> Op<'a, T> {
    pub fn n(data: &'a [T], ld: usize) -> Self {
        Self { data, ld, trans: false }
    }
    pub fn t(data: &'a [T], ld: usize) -> Self {
        Self { data, ld, trans: true }
    }
    /// (row stride, column stride) of op(X).
    fn strides(&self) -> (usize, usize) {
        if self.trans { (1, self.ld) } else { (self.ld, 1) }
    }
    /// Index of element (r, c) of op(X).
    fn at(&self, r: usize, c: usize) -> usize {
        let (rs, cs) = self.strides();
        r * rs + c * cs
    }
}

/// Products smaller than this many multiply-adds run on one thread.
const PAR_MIN_MACS: usize = 1 << 18;

/// `C (m × n, leading dimension n) = op(A) (m × k) · op(B) (k × n)`, added to `C` when
/// `accumulate`.
pub fn gemm<T: Scalar>(m: usize, n: usize, k: usize, a: Op<T>, b: Op<T>, c: &mut [T], accumulate: bool) {
    gemm_on(chosen().backend, m, n, k, a, b, c, accumulate)
}

/// [`gemm`] at a given [`Precision`]: `Bf16` runs f32 matrix-matrix products on oneMKL's bf16
/// GEMM where [`precision_available`] says it loaded (f64 products, matrix-vector shapes, and
/// every product where it did not load, run as [`gemm`]).
#[allow(clippy::too_many_arguments)]
pub fn gemm_with<T: Scalar>(
    precision: Precision,
    m: usize,
    n: usize,
    k: usize,
    a: Op<T>,
    b: Op<T>,
    c: &mut [T],
    accumulate: bool,
) {
    let bf16 = chosen().mkl.as_ref().and_then(|m| m.gemm_bf16);
    // Matrix-vector shapes are bound by memory, not arithmetic: rounding their operands first
    // would only add a pass, so they stay f32.
    let vector = m == 1 || n == 1;
    if let (Precision::Bf16, false, Some(f), Some(a32), Some(b32)) =
        (precision, vector, bf16, T::as_f32(a.data), T::as_f32(b.data))
    {
        if check_shapes(m, n, k, &a, &b, c, accumulate) {
            let c32 = T::as_f32_mut(c).expect("C has the operands' type");
            let a32 = Op { data: a32, ld: a.ld, trans: a.trans };
            let b32 = Op { data: b32, ld: b.ld, trans: b.trans };
            gemm_bf16(f, m, n, k, a32, b32, &mut c32[..m * n], accumulate);
        }
        return;
    }
    gemm(m, n, k, a, b, c, accumulate)
}

/// Whether `precision` runs as asked in this process (bf16 needs oneMKL with
/// `cblas_gemm_bf16bf16f32`), or why not.
pub fn precision_available(precision: Precision) -> Result<(), BackendError> {
    let lacks = |msg: String| Err(BackendError::Precision(msg));
    match precision {
        Precision::F32 => Ok(()),
        Precision::Bf16 => match &chosen().mkl {
            Some(m) if m.gemm_bf16.is_some() => Ok(()),
            Some(m) => {
                lacks(format!("precision = \"bf16\" needs cblas_gemm_bf16bf16f32, which {} lacks", m.version))
            }
            None => lacks(format!(
                "precision = \"bf16\" needs oneMKL ({}); run scripts/setup_mkl.sh",
                chosen().note
            )),
        },
    }
}

/// Whether oneMKL loaded in this process.
pub fn mkl_available() -> bool {
    chosen().mkl.is_some()
}

/// Bounds checks shared by every path; handles the empty cases and returns whether a product
/// remains to be computed.
fn check_shapes<T: Scalar>(
    m: usize,
    n: usize,
    k: usize,
    a: &Op<T>,
    b: &Op<T>,
    c: &mut [T],
    accumulate: bool,
) -> bool {
    if m == 0 || n == 0 {
        return false;
    }
    assert!(c.len() >= m * n, "gemm: C holds {} < {m} × {n}", c.len());
    if k == 0 {
        if !accumulate {
            c[..m * n].fill(T::zero());
        }
        return false;
    }
    assert!(a.data.len() > a.at(m - 1, k - 1), "gemm: A is smaller than {m} × {k}");
    assert!(b.data.len() > b.at(k - 1, n - 1), "gemm: B is smaller than {k} × {n}");
    true
}

/// [`gemm`] on a given backend (MKL falls back to the `gemm` crate where it did not load);
/// for tests and benches that compare the two.
#[allow(clippy::too_many_arguments)]
pub fn gemm_on<T: Scalar>(
    backend: Backend,
    m: usize,
    n: usize,
    k: usize,
    a: Op<T>,
    b: Op<T>,
    c: &mut [T],
    accumulate: bool,
) {
    if !check_shapes(m, n, k, &a, &b, c, accumulate) {
        return;
    }
    let c = &mut c[..m * n];
    match (backend, &chosen().mkl) {
        (Backend::Mkl, Some(mkl)) => mkl_split(T::cblas(mkl), m, n, k, a, b, c, accumulate),
        _ => gemm_crate(m, n, k, a, b, c, accumulate),
    }
}

/// One block of a split product: rows × columns × depth of `C = op(A) op(B)`, into the block
/// starting at address `c_ptr` with leading dimension `ldc`, accumulating or not.
trait BlockCall: Fn(Range<usize>, Range<usize>, Range<usize>, usize, usize, bool) + Sync {}
impl<F: Fn(Range<usize>, Range<usize>, Range<usize>, usize, usize, bool) + Sync> BlockCall for F {}

/// MKL's sequential GEMM, split into independent blocks run on the rayon pool.
#[allow(clippy::too_many_arguments)]
fn mkl_split<A: Sync, C: Scalar>(
    f: Cblas<A, C>,
    m: usize,
    n: usize,
    k: usize,
    a: Op<A>,
    b: Op<A>,
    c: &mut [C],
    accumulate: bool,
) {
    let call =
        |rows: Range<usize>, cols: Range<usize>, depth: Range<usize>, c_ptr: usize, ldc: usize, acc: bool| {
            let (mm, nn, kk) = (rows.len(), cols.len(), depth.len());
            if mm == 0 || nn == 0 {
                return;
            }
            let a_off = a.at(rows.start, depth.start);
            let b_off = b.at(depth.start, cols.start);
            // SAFETY: the asserts in `check_shapes` bound every access of op(A) and op(B) (the
            // bf16 copies have the f32 operands' layout); the blocks of C given to different
            // threads are disjoint (rows, columns, or a separate buffer), and `c_ptr` points at the
            // block's first element with leading dimension `ldc`.
            unsafe {
                f(
                    CBLAS_ROW_MAJOR,
                    cblas_trans(a.trans),
                    cblas_trans(b.trans),
                    mm as i32,
                    nn as i32,
                    kk as i32,
                    C::one(),
                    a.data.as_ptr().add(a_off),
                    a.ld as i32,
                    b.data.as_ptr().add(b_off),
                    b.ld as i32,
                    if acc { C::one() } else { C::zero() },
                    c_ptr as *mut C,
                    ldc as i32,
                )
            }
        };
    split_blocks(m, n, k, c, accumulate, call);
}

fn cblas_trans(trans: bool) -> i32 {
    if trans { CBLAS_TRANS } else { CBLAS_NO_TRANS }
}

thread_local! {
    /// The bf16 copies of the operands, kept between calls on this thread.
    static BF16_SCRATCH: RefCell<(Vec<u16>, Vec<u16>)> = const { RefCell::new((Vec::new(), Vec::new())) };
}

/// oneMKL's bf16 GEMM: op(A) and op(B) rounded to bf16 (the spans the product reads), split
/// over the pool as [`mkl_split`] splits f32 products.
#[allow(clippy::too_many_arguments)]
fn gemm_bf16(
    f: CblasGemmBf16,
    m: usize,
    n: usize,
    k: usize,
    a: Op<f32>,
    b: Op<f32>,
    c: &mut [f32],
    accumulate: bool,
) {
    let mut run = |a16: &mut Vec<u16>, b16: &mut Vec<u16>| {
        to_bf16(&a.data[..=a.at(m - 1, k - 1)], a16);
        to_bf16(&b.data[..=b.at(k - 1, n - 1)], b16);
        let a16 = Op { data: a16.as_slice(), ld: a.ld, trans: a.trans };
        let b16 = Op { data: b16.as_slice(), ld: b.ld, trans: b.trans };
        mkl_split(f, m, n, k, a16, b16, c, accumulate);
    };
    // A nested call on this thread (a rayon worker stealing another product while it waits)
    // gets buffers of its own.
    BF16_SCRATCH.with(|s| match s.try_borrow_mut() {
        Ok(mut bufs) => {
            let (a16, b16) = &mut *bufs;
            run(a16, b16)
        }
        Err(_) => run(&mut Vec::new(), &mut Vec::new()),
    });
}

/// Rounds to bfloat16, to nearest even, as `torch.Tensor.to(torch.bfloat16)` does (a NaN stays
/// a NaN, with its sign and high payload bits, where torch writes its canonical NaN).
/// `dst` is overwritten without being cleared first.
pub fn to_bf16(src: &[f32], dst: &mut Vec<u16>) {
    const CHUNK: usize = 1 << 15;
    dst.clear();
    dst.reserve(src.len());
    let convert = |s: &[f32], d: &mut [std::mem::MaybeUninit<u16>]| {
        crate::nn::with_simd(
            #[inline(always)]
            || {
                for (d, s) in d.iter_mut().zip(s) {
                    d.write(bf16_bits(*s));
                }
            },
        )
    };
    let spare = &mut dst.spare_capacity_mut()[..src.len()];
    if src.len() < 4 * CHUNK {
        convert(src, spare);
    } else {
        use rayon::prelude::*;
        spare.par_chunks_mut(CHUNK).zip(src.par_chunks(CHUNK)).for_each(|(d, s)| convert(s, d));
    }
    // SAFETY: every one of the first src.len() elements was written above.
    unsafe { dst.set_len(src.len()) };
}

/// One f32 rounded to bf16 bits (round to nearest, ties to even).
#[inline(always)]
pub fn bf16_bits(x: f32) -> u16 {
    let bits = x.to_bits();
    let rounded = (bits.wrapping_add(0x7fff + ((bits >> 16) & 1)) >> 16) as u16;
    let nan = (bits & 0x7fff_ffff) > 0x7f80_0000;
    if nan { ((bits >> 16) as u16) | 0x0040 } else { rounded }
}

/// Splits a product into independent blocks run on the rayon pool: blocks of rows of `C` (or
/// of columns, where `C` has fewer rows than columns), or — for the weight gradients' shape, a
/// small `C` summed over a long `k` (the batch) — two halves of `k` added at the end. The
/// blocks do not depend on the pool's size below two threads, so one and two threads give the
/// same bits.
fn split_blocks<T: Scalar>(
    m: usize,
    n: usize,
    k: usize,
    c: &mut [T],
    accumulate: bool,
    call: impl BlockCall,
) {
    let base = c.as_mut_ptr() as usize;
    let size = std::mem::size_of::<T>();
    if m * n * k < PAR_MIN_MACS {
        call(0..m, 0..n, 0..k, base, n, accumulate);
        return;
    }
    let blocks = rayon::current_num_threads().max(2);
    let call = &call;
    if k >= 4 * m.max(n) {
        // Two halves of k: the first into C, the second into a buffer added to C.
        let half = k / 2;
        let mut second = vec![T::zero(); m * n];
        let second_ptr = second.as_mut_ptr() as usize;
        rayon::join(
            || call(0..m, 0..n, 0..half, base, n, accumulate),
            || call(0..m, 0..n, half..k, second_ptr, n, false),
        );
        for (c, s) in c.iter_mut().zip(&second) {
            *c = c.add(*s);
        }
    } else if m >= n {
        let block = m.div_ceil(blocks);
        rayon::scope(|s| {
            for t in 0..blocks {
                let rows = (t * block).min(m)..((t + 1) * block).min(m);
                let ptr = base + rows.start * n * size;
                s.spawn(move |_| call(rows, 0..n, 0..k, ptr, n, accumulate));
            }
        });
    } else {
        let block = n.div_ceil(blocks);
        rayon::scope(|s| {
            for t in 0..blocks {
                let cols = (t * block).min(n)..((t + 1) * block).min(n);
                let ptr = base + cols.start * size;
                s.spawn(move |_| call(0..m, cols, 0..k, ptr, n, accumulate));
            }
        });
    }
}

fn gemm_crate<T: Scalar>(m: usize, n: usize, k: usize, a: Op<T>, b: Op<T>, c: &mut [T], accumulate: bool) {
    let threads =
        if m * n * k >= PAR_MIN_MACS { gemm::Parallelism::Rayon(0) } else { gemm::Parallelism::None };
    let (a_rs, a_cs) = a.strides();
    let (b_rs, b_cs) = b.strides();
    // SAFETY: the asserts in `gemm` keep every strided access inside the slices; T is f32 or f64.
    unsafe {
        gemm::gemm(
            m,
            n,
            k,
            c.as_mut_ptr(),
            1,
            n as isize,
            accumulate,
            a.data.as_ptr(),
            a_cs as isize,
            a_rs as isize,
            b.data.as_ptr(),
            b_cs as isize,
            b_rs as isize,
            T::one(),
            T::one(),
            false,
            false,
            false,
            threads,
        )
    }
}
