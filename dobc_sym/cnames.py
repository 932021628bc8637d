"""Names C reserves: its keywords and the identifiers of <math.h>, and the one function that
makes a model's names into C identifiers (:func:`c_identifiers`).

A leaf like functions.py: the model's name check and the C backend both read it.
"""
from __future__ import annotations

import re
from typing import Collection, Iterable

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


#: C++ keywords (to C++20) and alternative tokens: the header is included by C++ too
CXX_KEYWORDS = frozenset("""alignas alignof and and_eq asm bitand bitor catch char8_t char16_t
char32_t class compl concept consteval constexpr constinit const_cast co_await co_return
co_yield decltype delete dynamic_cast explicit export friend mutable namespace new noexcept not
not_eq nullptr operator or or_eq private protected public reinterpret_cast requires
static_assert static_cast template this thread_local throw try typeid typename using virtual
wchar_t xor xor_eq""".split())

#: keywords of C11, C23 and GNU C (-std=gnu17: asm, typeof) not among :data:`C_KEYWORDS`
C_EXTRA_KEYWORDS = frozenset("""asm typeof typeof_unqual alignas alignof constexpr nullptr
static_assert thread_local""".split())

#: object-like macros a translation unit with <math.h> may see: C99's, POSIX's M_* (on by
#: default under -std=gnu17), glibc's with _GNU_SOURCE and the compilers' own (gnu modes)
MACROS = frozenset("""HUGE_VAL HUGE_VALF HUGE_VALL INFINITY NAN SNAN SNANF SNANL FP_INFINITE
FP_NAN FP_NORMAL FP_SUBNORMAL FP_ZERO FP_FAST_FMA FP_FAST_FMAF FP_FAST_FMAL FP_ILOGB0
FP_ILOGBNAN FP_LLOGB0 FP_LLOGBNAN FP_INT_UPWARD FP_INT_DOWNWARD FP_INT_TOWARDZERO
FP_INT_TONEARESTFROMZERO FP_INT_TONEAREST MATH_ERRNO MATH_ERREXCEPT math_errhandling errno
M_E M_LOG2E M_LOG10E M_LN2 M_LN10 M_PI M_PI_2 M_PI_4 M_1_PI M_2_PI M_2_SQRTPI M_SQRT2
M_SQRT1_2 M_El M_LOG2El M_LOG10El M_LN2l M_LN10l M_PIl M_PI_2l M_PI_4l M_1_PIl M_2_PIl
M_2_SQRTPIl M_SQRT2l M_SQRT1_2l MAXFLOAT HUGE DOMAIN SING OVERFLOW UNDERFLOW TLOSS PLOSS
X_TLOSS linux unix i386 NULL""".split())

#: the macros of the FMI 2.0 headers (fmi2Functions.h, fmi2FunctionTypes.h,
#: fmi2TypesPlatform.h) and of the FMU's wrapper NAME_fmi2.c: the FMU compiles the C target's
#: files beside them, so a field named fmi2True or GUID would be macro-expanded there
FMI2_MACROS = frozenset("""FMI2_Export FMI2_FUNCTION_PREFIX fmi2CancelStep
fmi2CompletedIntegratorStep fmi2DeSerializeFMUstate fmi2DoStep fmi2EnterContinuousTimeMode
fmi2EnterEventMode fmi2EnterInitializationMode fmi2ExitInitializationMode fmi2False
fmi2FreeFMUstate fmi2FreeInstance fmi2FullName fmi2FunctionTypes_h fmi2Functions_h
fmi2GetBoolean fmi2GetBooleanStatus fmi2GetContinuousStates fmi2GetDerivatives
fmi2GetDirectionalDerivative fmi2GetEventIndicators fmi2GetFMUstate fmi2GetInteger
fmi2GetIntegerStatus fmi2GetNominalsOfContinuousStates fmi2GetReal fmi2GetRealOutputDerivatives
fmi2GetRealStatus fmi2GetStatus fmi2GetString fmi2GetStringStatus fmi2GetTypesPlatform
fmi2GetVersion fmi2Instantiate fmi2NewDiscreteStates fmi2Reset fmi2SerializeFMUstate
fmi2SerializedFMUstateSize fmi2SetBoolean fmi2SetContinuousStates fmi2SetDebugLogging
fmi2SetFMUstate fmi2SetInteger fmi2SetReal fmi2SetRealInputDerivatives fmi2SetString
fmi2SetTime fmi2SetupExperiment fmi2Terminate fmi2True fmi2TypesPlatform fmi2TypesPlatform_h
fmi2Version GUID N_REAL ANY GETTABLE SETTABLE""".split())

#: every name that breaks C or C++ as an identifier of its own (a struct field, a typedef):
#: keywords and object-like macros (the FMU's included); a function's local must avoid
#: <math.h>'s functions too
RESERVED = C_KEYWORDS | CXX_KEYWORDS | C_EXTRA_KEYWORDS | MACROS | FMI2_MACROS


def c_identifiers(names: Iterable[str], reserved: Collection[str] = RESERVED,
                  pattern: str | None = None) -> dict[str, str]:
    """Each of ``names`` as a C identifier, distinct from the others: the name itself, or with
    underscores appended until it is not ``reserved``, does not match ``pattern`` (a regular
    expression of names the caller makes itself, such as ``t[0-9]+``) and is not the result of
    an earlier name (``int`` and ``int_`` give ``int_`` and ``int__``).

    The one place the C target mangles a model's names: struct fields and locals alike (with
    :data:`RESERVED` and the names the target generates; locals add <math.h> and their own).
    """
    taken = set(reserved)
    pat = re.compile(pattern) if pattern else None
    out: dict[str, str] = {}
    for name in names:
        c = name
        while c in taken or (pat is not None and pat.fullmatch(c)):
            c += "_"
        taken.add(c)
        out[name] = c
    return out


def c_field_name(name: str) -> str:
    """A model name alone as a C struct field (:func:`c_identifiers` of it)."""
    return c_identifiers([name])[name]


def is_c_identifier(name) -> bool:
    """An ASCII identifier that is no C keyword."""
    return is_c_prefix(name) and name not in C_KEYWORDS


def is_c_prefix(name) -> bool:
    """An ASCII identifier: what the model's name must be, since it only ever begins longer C
    identifiers (``int`` gives ``int_dobc_step``, ``int_params``, ``int_dobc.h``), so a C
    keyword is as good a name as any other."""
    return isinstance(name, str) and name.isidentifier() and name.isascii()
