"""Names C reserves: its keywords and the identifiers of <math.h>.

No import of the C backend: the model's validation may read :data:`C_KEYWORDS` from here.
"""
from __future__ import annotations

#: C99 keywords, a few C++/stdbool words, NULL and main: no model name or C field may be one
C_KEYWORDS = frozenset("""auto break case char const continue default do double else enum extern
float for goto if inline int long register restrict return short signed sizeof static struct
switch typedef union unsigned void volatile while _Bool _Complex _Imaginary bool true false
NULL main""".split())

#: identifiers of C99 <math.h> (functions and macros): no generated local may take them
MATH_H = frozenset("""acos acosf acosh acoshf acoshl acosl asin asinf asinh asinhf asinhl asinl
atan atan2 atan2f atan2l atanf atanh atanhf atanhl atanl cbrt cbrtf cbrtl ceil ceilf ceill
copysign copysignf copysignl cos cosf cosh coshf coshl cosl erf erfc erfcf erfcl erff erfl exp
exp2 exp2f exp2l expf expl expm1 expm1f expm1l fabs fabsf fabsl fdim fdimf fdiml floor floorf
floorl fma fmaf fmal fmax fmaxf fmaxl fmin fminf fminl fmod fmodf fmodl frexp frexpf frexpl
hypot hypotf hypotl ilogb ilogbf ilogbl ldexp ldexpf ldexpl lgamma lgammaf lgammal llrint
llrintf llrintl llround llroundf llroundl log log10 log10f log10l log1p log1pf log1pl log2 log2f
log2l logb logbf logbl logf logl lrint lrintf lrintl lround lroundf lroundl modf modff modfl nan
nanf nanl nearbyint nearbyintf nearbyintl nextafter nextafterf nextafterl nexttoward
nexttowardf nexttowardl pow powf powl remainder remainderf remainderl remquo remquof remquol
rint rintf rintl round roundf roundl scalbln scalblnf scalblnl scalbn scalbnf scalbnl sin sinf
sinh sinhf sinhl sinl sqrt sqrtf sqrtl tan tanf tanh tanhf tanhl tanl tgamma tgammaf tgammal
trunc truncf truncl j0 j1 jn y0 y1 yn gamma float_t double_t fpclassify isfinite isgreater
isgreaterequal isinf isless islessequal islessgreater isnan isnormal isunordered signbit
HUGE_VAL HUGE_VALF HUGE_VALL INFINITY NAN FP_INFINITE FP_NAN FP_NORMAL FP_SUBNORMAL FP_ZERO
FP_FAST_FMA FP_FAST_FMAF FP_FAST_FMAL FP_ILOGB0 FP_ILOGBNAN MATH_ERRNO MATH_ERREXCEPT
math_errhandling errno""".split())


def c_field_name(name: str) -> str:
    """A model name as a C struct field: a C keyword gets a trailing underscore."""
    return name + "_" if name in C_KEYWORDS else name


def is_c_identifier(name) -> bool:
    """An ASCII identifier that is no C keyword."""
    return (isinstance(name, str) and name.isidentifier() and name.isascii()
            and name not in C_KEYWORDS)
