"""Elastic moduli E, G, A, A' three ways: fabric (method 1), incremental strain tests (method 2),
Hessian (method 3), each in named variants (docs/probe.md defines every one).

This module only names things (it imports nothing heavy, so that the experiment model and the
CLI's help can use the names without loading numba or scipy).
"""

# The methods, in the order they are shown: method 1, 2, 3.
METHODS = ("fabric", "incremental", "hessian")
METHOD_LABELS = {"fabric": "fabric (M1)", "incremental": "incremental (M2)",
                 "hessian": "hessian (M3)"}

# The variants of each method, by the key under which their results are reported (JSON object,
# probe-stage table prefix). The first variant of a method is its main one, the one the paper's
# figures use; its key is the method's own.
VARIANTS = {
    "fabric": ("fabric", "fabric_exact"),
    "incremental": ("incremental", "incremental_unloading", "incremental_central"),
    "hessian": ("hessian", "hessian_sliding", "hessian_sliding_unloading"),
}
ALL_VARIANTS = tuple(v for method in METHODS for v in VARIANTS[method])
VARIANT_METHOD = {v: method for method in METHODS for v in VARIANTS[method]}
VARIANT_LABELS = {
    "fabric": "M1 fabric, l = mean diameter (paper)",
    "fabric_exact": "M1 fabric, l = |l| (exact affine)",
    "incremental": "M2 loading step (paper's test)",
    "incremental_unloading": "M2 unloading step",
    "incremental_central": "M2 central ±delta (linear)",
    "hessian": "M3 sticking",
    "hessian_sliding": "M3 sliding, loading",
    "hessian_sliding_unloading": "M3 sliding, unloading",
}
VARIANT_DEFINITIONS = {
    "fabric": "Eq. (stiffness-tensor-1): affine, fixed contacts, |l| replaced by the mean "
              "diameter; E = z phi_paper kn / (2 pi) exactly",
    "fabric_exact": "the same sum with each contact's |l|^2 (the exact affine response of the "
                    "spring network, no prestress)",
    "incremental": "one strain step in the loading direction (d eps_v < 0; d gamma along "
                   "gamma), relaxed; contacts open, close and slide",
    "incremental_unloading": "the same step in the opposite direction",
    "incremental_central": "central difference of +-delta steps: the linear response "
                           "(sticking when no contact is exactly at the Coulomb cap)",
    "hessian": "exact linear response, every contact kept and sticking, prestress included",
    "hessian_sliding": "exact linear response with contacts near the Coulomb cap sliding "
                       "(d f_t = mu d f_n sign f_t) where the loading drives them, consistent",
    "hessian_sliding_unloading": "the same for the opposite strain direction",
}
# The probe stage runs these by default (of the methods it is given): all but method 3's
# unloading branch, which is one more consistency iteration per experiment and point and enters
# no decomposition (protocols/probe.py).
STAGE_VARIANTS = ("fabric", "fabric_exact", "incremental", "incremental_unloading",
                  "incremental_central", "hessian", "hessian_sliding")

# Method 1 in two forms: l = the mean diameter (the paper's) or each contact's |l| (exact).
FABRIC_FORMS = ("paper", "exact")

# Method 2, one-sided tests: the strain step of a loading or unloading test (from
# bench/probe_step_study.py, docs/probe.md: the smallest step at which contacts open, close and
# slide on the N = 1000 paper states), and the relaxation.
DEFAULT_STEP = 1e-4
RELAX_MODES = ("fire", "md")
# The step is applied in this many equal parts, each relaxed: a quasi-static step. One affine jump
# lets contacts at the cap slip on the way to equilibrium where the quasi-static path has them
# stick, an error that does not shrink with the step; k parts cut it about k-fold. At step 1e-4
# on the N = 1000 paper states, 10 parts are within 2% (A') and 0.2% (G) of 30 (docs/probe.md).
DEFAULT_SUBSTEPS = 10
# Damped MD (relax = "md"): background damping rate in units of sqrt(k / m_min) (k = kn, or the
# stiffest contact's for Hertz-Mindlin: timestep.reference_stiffness), and the most
# steps it may take per relaxation.
DEFAULT_MD_DAMPING = 0.5
MD_MAX_STEPS = 2_000_000

# Method 2, central differences (the linear variant): strain increment and FIRE tolerance.
# From `granmod bench accuracy` (bench/accuracy.md): delta = 1e-5 is on the time-error front.
DEFAULT_DELTA = 1e-5
DEFAULT_FTOL = 1e-8

# Method 3 with sliding: a contact with |f_t| >= (1 - cap_tol) mu f_n is at the Coulomb cap (a
# candidate for sliding). 1e-6: the cap to the accuracy of a relaxation to ftol = 1e-8; see
# docs/probe.md for what the relaxed paper states hold just below the cap.
DEFAULT_CAP_TOL = 1e-6
# The consistency iteration of the contact states stops after this many solves.
MAX_STATE_ITERATIONS = 50
