//! The sgemm call every conv and dense layer goes through, the pointer type that lets rayon
//! tasks write disjoint parts of one buffer, and `multiversion!`, which compiles an
//! arithmetic loop for AVX-512, AVX2 + FMA and baseline x86-64.

/// A raw pointer that may be shared across rayon tasks writing disjoint ranges.
#[derive(Clone, Copy)]
pub(crate) struct SendPtr(pub(crate) *mut f32);
unsafe impl Send for SendPtr {}
unsafe impl Sync for SendPtr {}

impl SendPtr {
    /// The pointer (a method, so closures capture the whole `Send` wrapper).
    pub(crate) fn get(self) -> *mut f32 {
        self.0
    }
}

/// A strided matrix operand of [`sgemm`]: pointer, column stride, row stride.
pub(crate) type Mat = (*const f32, isize, isize);

/// `dst[m, n] = lhs[m, k] rhs[k, n]`, or `+=` when `accumulate`; `dst` has column stride
/// `dst_cs` and row stride `dst_rs`. Single-threaded unless `parallel`.
///
/// # Safety
/// The pointers must cover the strided ranges the sizes imply.
#[allow(clippy::too_many_arguments)]
pub(crate) unsafe fn sgemm(
    [m, n, k]: [usize; 3],
    dst: *mut f32,
    dst_cs: isize,
    dst_rs: isize,
    accumulate: bool,
    lhs: Mat,
    rhs: Mat,
    parallel: bool,
) {
    let par = if parallel {
        gemm::Parallelism::Rayon(0)
    } else {
        gemm::Parallelism::None
    };
    gemm::gemm(
        m, n, k, dst, dst_cs, dst_rs, accumulate, lhs.0, lhs.1, lhs.2, rhs.0, rhs.1, rhs.2, 1.0,
        1.0, false, false, false, par,
    );
}

/// Defines `fn $name` with `$body` compiled three ways, AVX-512, AVX2 + FMA and baseline
/// x86-64, picked at run time: the workspace builds for generic x86-64, where these
/// arithmetic loops only vectorise to SSE2.
macro_rules! multiversion {
    ($(#[$doc:meta])* $vis:vis fn $name:ident($($arg:ident: $ty:ty),* $(,)?) $body:block) => {
        $(#[$doc])*
        #[allow(clippy::too_many_arguments)]
        $vis fn $name($($arg: $ty),*) {
            #[inline(always)]
            #[allow(clippy::too_many_arguments)]
            fn generic($($arg: $ty),*) $body
            #[cfg(target_arch = "x86_64")]
            {
                #[target_feature(enable = "avx512f,avx2,fma")]
                #[allow(clippy::too_many_arguments)]
                unsafe fn avx512($($arg: $ty),*) {
                    generic($($arg),*)
                }
                #[target_feature(enable = "avx2,fma")]
                #[allow(clippy::too_many_arguments)]
                unsafe fn avx2($($arg: $ty),*) {
                    generic($($arg),*)
                }
                if std::arch::is_x86_feature_detected!("avx512f") {
                    // SAFETY: the CPU has the features the function was compiled for.
                    return unsafe { avx512($($arg),*) };
                }
                if std::arch::is_x86_feature_detected!("avx2")
                    && std::arch::is_x86_feature_detected!("fma")
                {
                    // SAFETY: as above.
                    return unsafe { avx2($($arg),*) };
                }
            }
            generic($($arg),*)
        }
    };
}
pub(crate) use multiversion;
