// nmpcd's own sparse symmetric indefinite LDL' factorization of Ipopt's KKT
// matrices, behind the HSL MA27 calling convention (ma27id/ad/bd/cd), so that
// Ipopt 3.11 calls it with linear_solver=ma27 once register_with_ipopt() has
// handed the four functions to LSL_setMA27 (coin/HSLLoader.h).
//
// Ipopt's contract (what it relies on): ma27ad may be called once per
// structure and its IKEEP is kept; ma27bd is called for every matrix with the
// same IKEEP and must report the inertia in INFO(15) exactly (Ipopt corrects
// it by regularising), -3 / -4 with the size needed when IW / A is short (it
// calls again with bigger arrays), and -5 when the matrix is singular (it
// then regularises with delta_c, then delta_w); ma27cd solves with what
// ma27bd left in IW and A.
//
// How it works:
//  - ma27ad (once per structure): a fill-reducing order (SuiteSparse AMD on the
//    pattern of A + A'), then a pass that delays every "dual" row until all the
//    columns it touches are eliminated (the duals are the trailing independent
//    set: Ipopt orders the unknowns [x, s, y_c, y_d] and the y-block is
//    diagonal, so a multiplier row with its structurally zero diagonal is never
//    pivoted on before its primal neighbours), then the elimination tree and
//    the column counts of L. All of it is written to IKEEP (perm, parent,
//    column counts: 3N ints; three flag bits per vertex in the high bits of
//    perm) -- the only analysis output Ipopt keeps. NRLNEC is sized for the
//    larger nnz(L) of the inequality rows all late and all early.
//  - Inequality rows. A "candidate" row is a dual with "private" primals --
//    primals whose only neighbour is that row: Ipopt's slack s of d(x) - s = 0
//    (diagonal Sigma_s + delta_w, entry -1) and nmpcd's soft-obstacle slack --
//    and at least one shared neighbour (an obstacle row: the node's x_k, y_k).
//    Its private primals always go right before it (no fill: they touch only
//    it), and they give it the pivot d_w = -delta_c - sum a_wv^2 / a_vv, never
//    zero. Late (after its node's states, as every dual in the ma27ad order),
//    the rows of one node become a clique in L through x_k, y_k: nnz(L) grows
//    with the square of the obstacles per node. Early (before the node's first
//    state) a row adds a rank-one term a a' / |d_w| among the two states it
//    touches and no fill at all. Early is what makes an active row dangerous:
//    with Sigma_s ~ 1e10 its d_w ~ -1e-10 and the node's states would get
//    ~1e10 a a' (the condensed, ill-conditioned system). So before every
//    factorization, from the values, a row goes early only if its pivot
//    passes a threshold test against what it spreads:
//      |d_w| >= 0.01 sum_j |a_wj| over its shared neighbours j
//    (threshold partial pivoting's test, with the 1-norm, which bounds the
//    entries even where a triplet is split into duplicates). Inactive rows
//    (Sigma_s ~ 1e-12, |d_w| ~ 1e12) go early, active ones late; only the
//    active rows of a node form a clique. When the rows that pass differ from
//    those early in IKEEP's order, ma27bd rebuilds the order (linear time) and
//    the elimination tree and column counts (O(nnz(L))) into IKEEP; otherwise
//    it pays one pass over the triplets. Sylvester's law holds for any order,
//    so the inertia is still the signs of D.
//  - ma27bd (every matrix): places the inequality rows for these values as
//    above, rebuilds the permuted upper-triangular CSC from the triplets by a
//    counting sort (O(NZ + N); duplicates are summed because the numeric phase
//    scatter-adds), then an up-looking LDL' with 1x1 pivots in the order IKEEP
//    holds (T. Davis's LDL algorithm). L's structure, L, D and the permutation
//    stay in IW and A for ma27cd. By Sylvester's law of inertia the signs of D
//    are the exact inertia of the matrix factored, so INFO(15) is the number
//    of negative d_k. A pivot that a threshold-pivoting code would refuse is
//    reported as singular (INFO(1) = -5, INFO(2) = step), so that Ipopt
//    regularises instead of us reporting a sign that rounding decided: with
//    u = CNTL(1) (Ipopt's ma27_pivtol),
//      (a) |d_k| <= max(16 (m+1) eps, u^2) s_k, s_k = |a_kk| + sum_j
//          |l_kj y_j| over the m terms subtracted: d_k is zero up to its
//          rounding error (~ m eps s_k), or an exact zero. (Not u s_k: that
//          refuses pivots with several correct digits, and Ipopt then
//          regularises solves that need none.) Or
//      (b) s_k > max|a_ij| / u: s_k is also the diagonal of |L||D||L'|,
//          which bounds every entry of it (Cauchy-Schwarz), so the backward
//          error of the factorization stays below ~n eps/u relative to
//          max|a_ij| (Higham, ch. 11). (Not MA27's test |l_jk| <= 1/u: an
//          inactive inequality's slack, Sigma_s ~ 1e-10, gives |l| ~ 1e10
//          that only feeds its own multiplier's diagonal, harmless.)
//    A primal pivot that is an exact zero with nothing summed into it (a
//    terminal state that no cost weighs, in the actuated model) makes ma27bd
//    analyse once more, with the primals whose diagonal is exactly zero
//    delayed like duals (until their dual has formed a pivot), and write that
//    order to IKEEP, which Ipopt keeps for every later ma27bd.
//  - ma27cd: permute, L, D, L', permute back, from A and IW alone.
//
// The measurements behind the threshold 0.01, the tests (a) and (b) and the
// re-analysis are in docs/benchmark.md ("MUMPS against nmpcd's LDLᵀ").
//
// Thread safety: the four functions keep no state between calls except in the
// arrays Ipopt passes (IKEEP, IW, A), so two Ipopt instances in two threads
// factor in parallel. The only process-wide state is the registration (four
// function pointers in libipopt, set once) and the diagnostic counters below.
#pragma once

#include <atomic>
#include <cstdint>

namespace nmpc::kkt {

// The HSL MA27 interface as Ipopt 3.11 calls it (HSLLoader.h's ma27*_t).
// Arrays are 1-based in the Fortran sense; INFO has 20 entries.
void ma27id(int* ICNTL, double* CNTL);
void ma27ad(int* N, int* NZ, const int* IRN, const int* ICN, int* IW, int* LIW, int* IKEEP,
            int* IW1, int* NSTEPS, int* IFLAG, int* ICNTL, double* CNTL, int* INFO, double* OPS);
void ma27bd(int* N, int* NZ, const int* IRN, const int* ICN, double* A, int* LA, int* IW, int* LIW,
            int* IKEEP, int* NSTEPS, int* MAXFRT, int* IW1, int* ICNTL, double* CNTL, int* INFO);
// The 12th argument is Ipopt 3.11's CNTL (HSL's MA27CD takes INFO there): read nothing, write nothing.
void ma27cd(int* N, double* A, int* LA, int* IW, int* LIW, double* W, int* MAXFRT, double* RHS,
            int* IW1, int* NSTEPS, int* ICNTL, double* CNTL);

// Hands the four functions to Ipopt (LSL_setMA27), once per process; safe to
// call from any thread, any number of times.
void register_with_ipopt();

// Diagnostics only (relaxed atomics, never read by the factorization).
struct Stats {
  std::atomic<std::int64_t> analyses{0}, factorizations{0}, singular_cancel{0}, singular_growth{0},
      short_arrays{0}, solves{0}, reanalyses{0}, reorders{0};
  // nnz(L) and N of the last analysis (gauges), and the multiply-adds of all
  // successful factorizations (sum over columns of nnz(L_:k)^2, Davis's count)
  // and their nnz(L) summed.
  std::atomic<std::int64_t> last_lnz{0}, last_n{0}, factor_flops{0}, factor_lnz{0};
};
Stats& stats();

}  // namespace nmpc::kkt
