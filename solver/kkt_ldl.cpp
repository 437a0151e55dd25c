// nmpcd's sparse LDL' behind the MA27 interface (see kkt_ldl.hpp for the
// algorithm and the thread-safety argument).
#include "solver/kkt_ldl.hpp"

#include <coin/HSLLoader.h>
#include <suitesparse/amd.h>

#include <algorithm>
#include <climits>
#include <cmath>
#include <cstdint>
#include <limits>
#include <mutex>
#include <vector>

namespace nmpc::kkt {

namespace {

// IW layout written by ma27bd and read by ma27cd (0-based offsets into IW / A).
constexpr int kMagic = 0x4e4d5043;  // "NMPC": IW really holds our factors
enum Header { hMagic, hN, hLnz, hLx, hD, hP, hLp, hLi, kHeader };

// Everything ma27bd needs, as sizes in doubles and ints.
struct Sizes {
  std::int64_t reals = 0, ints = 0;
  // A: [input values NZ | Lx lnz | D N | Y N | Cx NZ]
  static Sizes of(int n, int nz, std::int64_t lnz) {
    Sizes s;
    s.reals = 2 * std::int64_t(nz) + lnz + 2 * std::int64_t(n);
    // IW: [header | P N | Lp N+1 | Li lnz | Cp N+1 | Ci NZ | Lnz N]
    s.ints = kHeader + 4 * std::int64_t(n) + 2 + lnz + nz;
    return s;
  }
};

// The diagonal of the matrix: its diagonal triplets summed (Ipopt may split an entry).
std::vector<double> diagonal_of(int n, int nz, const int* IRN, const int* ICN, const double* A) {
  std::vector<double> diag(n, 0.0);
  for (int t = 0; t < nz; ++t)
    if (IRN[t] == ICN[t]) diag[IRN[t] - 1] += A[t];
  return diag;
}

std::int64_t lnz_of(int n, const int* counts) {
  std::int64_t s = 0;
  for (int k = 0; k < n; ++k) s += counts[k];
  return s;
}

}  // namespace

Stats& stats() {
  static Stats s;
  return s;
}

void ma27id(int* ICNTL, double* CNTL) {
  // MA27's defaults; Ipopt overwrites ICNTL(1..2) and CNTL(1) (pivtol).
  for (int i = 0; i < 30; ++i) ICNTL[i] = 0;
  ICNTL[0] = 6;
  ICNTL[1] = 6;
  CNTL[0] = 0.1;
  CNTL[1] = 1.0;
  CNTL[2] = 0.0;
  CNTL[3] = 0.0;
  CNTL[4] = 0.0;
}

namespace {
// The first index of the trailing independent set (the duals).
int dual_start(int nz, const int* IRN, const int* ICN) {
  int p = 0;
  for (int t = 0; t < nz; ++t) {
    const int i = IRN[t] - 1, j = ICN[t] - 1;
    if (i != j) p = std::max(p, std::min(i, j) + 1);
  }
  return p;
}

// A row is eliminated early (before its shared primals) only when its pivot,
// formed from its private primals alone, passes a threshold test against the
// entries it then spreads: |d_w| >= kEarlyPivot sum_j |a_wj| over its shared
// neighbours j (see kkt_ldl.hpp, "inequality rows").
constexpr double kEarlyPivot = 0.01;

// The pattern of A + A' without the diagonal, both triangles, as CSC
// (duplicates kept: harmless for AMD and for the symbolic pass).
struct Pattern {
  std::vector<int> Ap, Ai;
};
void build_pattern(int n, int nz, const int* IRN, const int* ICN, Pattern& g) {
  g.Ap.assign(n + 1, 0);
  for (int t = 0; t < nz; ++t) {
    const int i = IRN[t] - 1, j = ICN[t] - 1;
    if (i == j) continue;
    ++g.Ap[i + 1];
    ++g.Ap[j + 1];
  }
  for (int k = 0; k < n; ++k) g.Ap[k + 1] += g.Ap[k];
  std::vector<int> next(g.Ap.begin(), g.Ap.end() - 1);
  g.Ai.assign(std::max(g.Ap[n], 1), 0);
  for (int t = 0; t < nz; ++t) {
    const int i = IRN[t] - 1, j = ICN[t] - 1;
    if (i == j) continue;
    g.Ai[next[j]++] = i;
    g.Ai[next[i]++] = j;
  }
}

// The inequality-row structure, from the triplets alone (IRN / ICN in range,
// checked by ma27ad). A "private" primal has no neighbour but one dual (Ipopt's
// slack s of d(x) - s = 0, nmpcd's soft-obstacle slack); a "candidate" row is
// a dual with a private primal and at least one shared neighbour (a primal
// that is not its private one). Every off-diagonal entry joins a primal
// (index < p) to a primal or a dual: the duals [p, n) have no edge among them.
struct Rows {
  int n = 0, p = 0, candidates = 0;
  std::vector<int> owner;  // private primal -> its candidate row, else -1
  std::vector<char> cand;
};
void row_structure(int n, int nz, const int* IRN, const int* ICN, Rows& r) {
  r.n = n;
  r.p = dual_start(nz, IRN, ICN);
  const int p = r.p;
  r.owner.assign(n, -1);  // -1 no neighbour yet, -2 more than one / a primal one
  r.cand.assign(n, 0);
  for (int t = 0; t < nz; ++t) {
    const int i = IRN[t] - 1, j = ICN[t] - 1;
    if (i == j) continue;
    const int lo = std::min(i, j), hi = std::max(i, j);
    if (hi < p) {
      r.owner[lo] = r.owner[hi] = -2;
    } else if (r.owner[lo] == -1) {
      r.owner[lo] = hi;
    } else if (r.owner[lo] != hi) {
      r.owner[lo] = -2;
    }
  }
  std::vector<char> shared(n, 0), priv(n, 0);
  for (int t = 0; t < nz; ++t) {
    const int i = IRN[t] - 1, j = ICN[t] - 1;
    const int lo = std::min(i, j), hi = std::max(i, j);
    if (i == j || hi < p) continue;
    (r.owner[lo] == hi ? priv : shared)[hi] = 1;
  }
  r.candidates = 0;
  for (int w = p; w < n; ++w) {
    r.cand[w] = priv[w] && shared[w];
    r.candidates += r.cand[w];
  }
  for (int v = 0; v < p; ++v)  // a private primal of a non-candidate stays where AMD put it
    if (r.owner[v] < 0 || !r.cand[r.owner[v]]) r.owner[v] = -1;
}

// IKEEP's first N ints hold the order with three flags per vertex in the high
// bits (n < 2^28, checked by ma27ad), so that ma27bd need not find the
// inequality-row structure again: a candidate row, a private primal, and
// whether the candidate row is early in this order.
constexpr int kCand = 1, kPriv = 2, kEarly = 4;
constexpr int kFlagShift = 28, kIndexMask = (1 << kFlagShift) - 1;
std::vector<char> flags_of(const Rows& r) {
  std::vector<char> f(r.n, 0);
  for (int v = 0; v < r.n; ++v) f[v] = (r.cand[v] ? kCand : 0) | (r.owner[v] >= 0 ? kPriv : 0);
  return f;
}
// flags without kEarly; early: per vertex (only candidates read).
void put_flags(int n, const std::vector<char>& flags, const std::vector<char>& early, int* IKEEP) {
  for (int k = 0; k < n; ++k) {
    const int v = IKEEP[k];
    IKEEP[k] |= (flags[v] | ((flags[v] & kCand) && early[v] ? kEarly : 0)) << kFlagShift;
  }
}

// Which candidate rows may go early, from the values A (summed duplicates;
// diag: diagonal_of A): the pivot d_w = a_ww - sum a_wv^2 / a_vv over its
// private primals v must pass |d_w| >= kEarlyPivot sum |a_wj| over its shared
// neighbours j. A private primal's only neighbour is its row, so every entry
// between a private primal and a candidate row is that row's own.
std::vector<char> classify(int n, const std::vector<char>& flags, const std::vector<double>& diag, int nz,
                           const int* IRN, const int* ICN, const double* A) {
  std::vector<double> aux(n, 0.0);  // aux: coupling of a private, sum |a| of a row
  std::vector<int> owner(n, -1);
  for (int t = 0; t < nz; ++t) {
    const int i = IRN[t] - 1, j = ICN[t] - 1;
    if (i == j) continue;
    const int lo = std::min(i, j), hi = std::max(i, j);
    if (!(flags[hi] & kCand)) continue;
    if (flags[lo] & kPriv) {
      owner[lo] = hi;
      aux[lo] += A[t];
    } else {
      aux[hi] += std::fabs(A[t]);  // >= max |a_wj| even with split duplicates
    }
  }
  std::vector<double> d(diag);
  std::vector<char> early(n, 0), ok(n, 1);
  for (int v = 0; v < n; ++v) {
    const int w = owner[v];
    if (w < 0) continue;
    if (diag[v] == 0.0) ok[w] = 0;
    else d[w] -= aux[v] * aux[v] / diag[v];
  }
  for (int w = 0; w < n; ++w)
    if (flags[w] & kCand)  // NaN / Inf fail the test (and factor_once reports them)
      early[w] = ok[w] && std::isfinite(d[w]) && d[w] != 0.0 && std::fabs(d[w]) >= kEarlyPivot * aux[w];
  return early;
}

// The order: the "base" vertices (neither candidate rows nor their private
// primals) in the order of perm_in, and each candidate row right after its
// private primals, placed before its first shared neighbour (early) or after
// its last shared neighbour with a nonzero diagonal (late). A late row thus
// waits for its primals, as the other duals do, but not for a primal with a
// zero diagonal (which waits for its dual; see the delay pass). diag: the
// diagonal (null: all nonzero).
std::vector<int> place_rows(int n, const std::vector<char>& flags, const std::vector<char>& early, int nz,
                            const int* IRN, const int* ICN, const int* perm_in, const std::vector<double>* diag) {
  std::vector<int> key(n, -1), owner(n, -1);  // key: first the base position of a base vertex
  int nb = 0;
  for (int k = 0; k < n; ++k) {
    const int v = perm_in[k];
    if (flags[v] == 0) key[v] = nb++;
  }
  std::vector<int> first(n, -1), last(n, -1);
  for (int t = 0; t < nz; ++t) {
    const int i = IRN[t] - 1, j = ICN[t] - 1;
    const int lo = std::min(i, j), hi = std::max(i, j);
    if (i == j || !(flags[hi] & kCand)) continue;
    if (flags[lo] & kPriv) {
      owner[lo] = hi;
      continue;
    }
    if (first[hi] < 0 || key[lo] < key[first[hi]]) first[hi] = lo;
    if ((diag == nullptr || (*diag)[lo] != 0.0) && (last[hi] < 0 || key[lo] > key[last[hi]])) last[hi] = lo;
  }
  // Keys: base vertex at base position b -> 3b + 1; a row before it 3b, after
  // it 3b + 2, with its private primals; bucket order: privates, then rows.
  for (int v = 0; v < n; ++v)
    if (flags[v] == 0) key[v] = 3 * key[v] + 1;
  for (int w = 0; w < n; ++w)
    if (flags[w] & kCand)
      key[w] = (early[w] || last[w] < 0) ? 3 * (key[first[w]] / 3) : 3 * (key[last[w]] / 3) + 2;
  for (int v = 0; v < n; ++v)
    if (owner[v] >= 0) key[v] = key[owner[v]];
  std::vector<int>& start = first;  // (reused)
  start.assign(3 * nb + 1, 0);
  for (int v = 0; v < n; ++v) ++start[key[v] + 1];
  for (int b = 0; b < 3 * nb; ++b) start[b + 1] += start[b];
  std::vector<int> perm(n);
  for (int v = 0; v < n; ++v)
    if (!(flags[v] & kCand)) perm[start[key[v]]++] = v;
  for (int w = 0; w < n; ++w)
    if (flags[w] & kCand) perm[start[key[w]]++] = w;
  return perm;
}

// Elimination tree and column counts of L (Davis, LDL: ldl_symbolic) for the
// order perm, into IKEEP (perm, parent, counts). Returns nnz(L).
std::int64_t symbolic(int n, const Pattern& g, const std::vector<int>& perm, int* IKEEP, double* ops) {
  int* P = IKEEP;
  int* parent = IKEEP + n;
  int* counts = IKEEP + 2 * n;
  std::vector<int> pinv(n), flag(n);
  for (int k = 0; k < n; ++k) {
    P[k] = perm[k];
    pinv[perm[k]] = k;
  }
  for (int k = 0; k < n; ++k) {
    parent[k] = -1;
    flag[k] = k;
    counts[k] = 0;
    const int kk = P[k];
    for (int q = g.Ap[kk]; q < g.Ap[kk + 1]; ++q) {
      for (int i = pinv[g.Ai[q]]; i < k && flag[i] != k; i = parent[i]) {
        if (parent[i] == -1) parent[i] = k;
        ++counts[i];
        flag[i] = k;
      }
    }
  }
  double f = 0;
  for (int k = 0; k < n; ++k) f += double(counts[k]) * counts[k];
  if (ops != nullptr) *ops = f;
  return lnz_of(n, counts);
}

// zero_diag (optional, from ma27bd): primals whose diagonal value is exactly
// zero, to be delayed like the duals (see the delay pass).
void analyse(int n, int nz, const int* IRN, const int* ICN, int* IKEEP, int* NSTEPS, int* INFO, double* OPS,
             const std::vector<char>* zero_diag = nullptr);
}  // namespace

void ma27ad(int* N, int* NZ, const int* IRN, const int* ICN, int* /*IW*/, int* /*LIW*/, int* IKEEP,
            int* /*IW1*/, int* NSTEPS, int* /*IFLAG*/, int* /*ICNTL*/, double* /*CNTL*/, int* INFO,
            double* OPS) {
  stats().analyses.fetch_add(1, std::memory_order_relaxed);
  for (int i = 0; i < 20; ++i) INFO[i] = 0;
  // No exception may unwind into Ipopt's C loader: out of memory is a fatal code.
  try {
    analyse(*N, *NZ, IRN, ICN, IKEEP, NSTEPS, INFO, OPS);
  } catch (...) {
    INFO[0] = -1;
  }
}

namespace {
// MA27's checks of the triplets: INFO(1) = -1 (N < 1), -2 (NZ < 0), or the
// warning +1 with INFO(2) bad indices, which Ipopt treats as fatal. True: fine.
bool input_ok(int n, int nz, const int* IRN, const int* ICN, int* INFO) {
  if (n < 1) {
    INFO[0] = -1;
    return false;
  }
  if (nz < 0) {
    INFO[0] = -2;
    return false;
  }
  int bad = 0;
  for (int t = 0; t < nz; ++t) {
    const int i = IRN[t] - 1, j = ICN[t] - 1;
    if (i < 0 || i >= n || j < 0 || j >= n) ++bad;
  }
  if (bad > 0) {
    INFO[0] = 1;
    INFO[1] = bad;
    return false;
  }
  return true;
}

// The fill-reducing order of A + A' (SuiteSparse AMD). False: out of memory
// or invalid input.
bool amd_order_of(int n, const Pattern& g, std::vector<int>& amd) {
  amd.resize(n);
  double control[AMD_CONTROL], info[AMD_INFO];
  amd_defaults(control);
  const int st = amd_order(n, g.Ap.data(), g.Ai.data(), amd.data(), control, info);
  return st == AMD_OK || st == AMD_OK_BUT_JUMBLED;
}

// The AMD order with each dual [p, n) delayed until every column it touches
// is eliminated (its neighbours are all primal: the dual block has no edges).
// Then its pivot is -delta_c - a H_S^-1 a' over what was eliminated, and the
// duals eliminated so far have a Schur complement of full rank. (The
// candidate rows are then taken out of this order and put back by
// place_rows, early or late.)
//
// A primal with an exactly zero diagonal (zero_diag: a terminal state no cost
// weighs, seen by ma27bd) is a second kind that waits: for every neighbour
// that is not of its kind, duals included, so that its dual has formed a
// nonzero pivot first. Duals wait for the free primals only; no cycle is
// possible.
std::vector<int> delay_duals(int n, int p, const Pattern& g, const std::vector<int>& amd,
                             const std::vector<char>* zero_diag) {
  const std::vector<int>& Ap = g.Ap;
  const std::vector<int>& Ai = g.Ai;
  enum Kind : char { kFree, kDual, kZero };
  std::vector<char> kind(n, kFree);
  for (int v = 0; v < n; ++v)
    if (v >= p) kind[v] = kDual;
    else if (zero_diag != nullptr && (*zero_diag)[v]) kind[v] = kZero;
  auto waits_on = [&](int w, int v) {
    return (kind[w] == kDual && kind[v] == kFree) || (kind[w] == kZero && kind[v] != kZero);
  };
  std::vector<int> pending(n, 0), perm, ready;
  std::vector<char> waiting(n, 0), emitted(n, 0);
  perm.reserve(n);
  for (int w = 0; w < n; ++w)  // duplicates are counted as often as they are decremented
    for (int q = Ap[w]; q < Ap[w + 1]; ++q) pending[w] += waits_on(w, Ai[q]);
  auto emit = [&](int v0) {
    ready.push_back(v0);
    while (!ready.empty()) {
      const int v = ready.back();
      ready.pop_back();
      emitted[v] = 1;
      perm.push_back(v);
      for (int q = Ap[v]; q < Ap[v + 1]; ++q) {
        const int w = Ai[q];
        if (waits_on(w, v) && --pending[w] == 0 && waiting[w]) {
          waiting[w] = 0;
          ready.push_back(w);
        }
      }
    }
  };
  for (int k = 0; k < n; ++k) {
    const int v = amd[k];
    if (emitted[v] || waiting[v]) continue;
    if (pending[v] == 0) emit(v);
    else waiting[v] = 1;
  }
  for (int k = 0; k < n; ++k)  // not reached (no cycles), but the order must be complete
    if (!emitted[amd[k]]) emit(amd[k]);
  return perm;
}

// Into IKEEP: the order `perm` with the candidate rows late (the order without
// values), its elimination tree and column counts, and the flags. Returns,
// for the array sizes, the larger nnz(L) of all rows late and all early.
std::int64_t order_rows_late(int n, int nz, const int* IRN, const int* ICN, const Pattern& g, const Rows& rows,
                             const std::vector<int>& perm, const std::vector<char>* zero_diag, int* IKEEP,
                             double* ops) {
  std::vector<double> diag;
  if (zero_diag != nullptr) {  // a late row must not wait for a zero-diagonal primal
    diag.assign(n, 1.0);
    for (int v = 0; v < rows.p; ++v)
      if ((*zero_diag)[v]) diag[v] = 0.0;
  }
  const std::vector<double>* dg = zero_diag != nullptr ? &diag : nullptr;
  const std::vector<char> flags = flags_of(rows), all_early(n, 1), all_late(n, 0);
  std::int64_t lnz = 0;
  if (rows.candidates > 0) {
    std::vector<int> scratch(3 * n);
    lnz = symbolic(n, g, place_rows(n, flags, all_early, nz, IRN, ICN, perm.data(), dg), scratch.data(), nullptr);
  }
  lnz = std::max(lnz, symbolic(n, g, place_rows(n, flags, all_late, nz, IRN, ICN, perm.data(), dg), IKEEP, ops));
  put_flags(n, flags, all_late, IKEEP);
  return lnz;
}

void analyse(int n, int nz, const int* IRN, const int* ICN, int* IKEEP, int* NSTEPS, int* INFO, double* OPS,
             const std::vector<char>* zero_diag) {
  if (!input_ok(n, nz, IRN, ICN, INFO)) return;
  Pattern g;
  build_pattern(n, nz, IRN, ICN, g);
  Rows rows;
  row_structure(n, nz, IRN, ICN, rows);
  std::vector<int> amd;
  if (!amd_order_of(n, g, amd)) {
    INFO[0] = -1;  // out of memory / invalid: fatal for Ipopt either way
    return;
  }
  const std::vector<int> perm = delay_duals(n, rows.p, g, amd, zero_diag);
  if (n > kIndexMask) {  // IKEEP's flag bits (and far beyond any OCP nmpcd builds)
    INFO[0] = -1;
    return;
  }
  double ops = 0;
  const std::int64_t lnz = order_rows_late(n, nz, IRN, ICN, g, rows, perm, zero_diag, IKEEP, &ops);
  const Sizes s = Sizes::of(n, nz, lnz);
  if (s.reals > INT_MAX || s.ints > INT_MAX) {
    INFO[0] = -1;
    return;
  }
  *NSTEPS = 1;
  stats().last_lnz.store(lnz_of(n, IKEEP + 2 * n), std::memory_order_relaxed);
  stats().last_n.store(n, std::memory_order_relaxed);
  INFO[4] = static_cast<int>(s.reals);  // NRLNEC
  INFO[5] = static_cast<int>(s.ints);   // NIRNEC
  INFO[6] = INFO[4];                    // NRLADU (MA27: reals for the factors)
  INFO[7] = INFO[5];
  INFO[8] = INFO[4];
  INFO[9] = INFO[5];
  *OPS = ops;
}

// Before every factorization: the order for these values (which candidate
// rows go early), written to IKEEP when it differs from the one there.
// Linear in NZ + N, plus nnz(L) when the order changes.
void reorder(int n, int nz, const int* IRN, const int* ICN, const double* A, int* IKEEP) {
  std::vector<char> flags(n), was_early(n, 0);
  std::vector<int> perm_in(n);
  bool any = false;
  for (int k = 0; k < n; ++k) {
    const int v = IKEEP[k] & kIndexMask;
    const int f = IKEEP[k] >> kFlagShift;
    perm_in[k] = v;
    flags[v] = static_cast<char>(f & (kCand | kPriv));
    was_early[v] = (f & kEarly) != 0;
    any = any || (f & kCand);
  }
  if (!any) return;
  const std::vector<double> diag = diagonal_of(n, nz, IRN, ICN, A);
  const std::vector<char> early = classify(n, flags, diag, nz, IRN, ICN, A);
  // The same rows early: keep the order (also the late rows' places, which
  // a zero diagonal could shift; if one does, the exact zero pivot makes
  // ma27bd analyse again).
  bool same = true;
  for (int v = 0; v < n && same; ++v) same = !(flags[v] & kCand) || early[v] == was_early[v];
  if (same) return;
  const std::vector<int> perm = place_rows(n, flags, early, nz, IRN, ICN, perm_in.data(), &diag);
  if (perm == perm_in) {  // (an early row that lands where the late one was)
    std::copy(perm.begin(), perm.end(), IKEEP);
    put_flags(n, flags, early, IKEEP);
    return;
  }
  Pattern g;
  build_pattern(n, nz, IRN, ICN, g);
  symbolic(n, g, perm, IKEEP, nullptr);
  put_flags(n, flags, early, IKEEP);
  stats().reorders.fetch_add(1, std::memory_order_relaxed);
  stats().last_lnz.store(lnz_of(n, IKEEP + 2 * n), std::memory_order_relaxed);
}
}  // namespace

namespace {
// Where the factors live in Ipopt's arrays (0-based):
//   A:  [input values NZ | Lx lnz | D N | Y N | Cx NZ]
//   IW: [header | P N | Lp N+1 | Li lnz | Cp N+1 | Ci NZ | Lnz N]
// L is stored by columns (Lp, Li, Lx), D its diagonal, P the order; C (Cp,
// Ci, Cx) is the permuted upper triangle of the input, Y and Lnz scratch.
struct Factors {
  int n = 0, lnz = 0;
  double *Lx, *D, *Y, *Cx;
  int *P, *Lp, *Li, *Cp, *Ci, *Lnz;
};

// False (INFO(1) = -3 / -4, INFO(2) the size needed) when IW or A is too short.
bool arrays_fit(const Sizes& need, const int* LA, const int* LIW, int* INFO) {
  if (*LIW >= need.ints && *LA >= need.reals) return true;
  stats().short_arrays.fetch_add(1, std::memory_order_relaxed);
  const bool iw_short = *LIW < need.ints;
  INFO[0] = iw_short ? -3 : -4;
  INFO[1] = static_cast<int>(iw_short ? need.ints : need.reals);
  return false;
}

// The layout above, its header (what ma27cd reads), the order from IKEEP and
// L's column starts from IKEEP's column counts.
Factors lay_out(int n, int nz, int lnz, double* A, int* IW, const int* IKEEP) {
  Factors f;
  f.n = n;
  f.lnz = lnz;
  f.Lx = A + nz;
  f.D = f.Lx + lnz;
  f.Y = f.D + n;
  f.Cx = f.Y + n;
  f.P = IW + kHeader;
  f.Lp = f.P + n;
  f.Li = f.Lp + n + 1;
  f.Cp = f.Li + lnz;
  f.Ci = f.Cp + n + 1;
  f.Lnz = f.Ci + nz;
  int* h = IW;
  h[hMagic] = kMagic;
  h[hN] = n;
  h[hLnz] = lnz;
  h[hLx] = nz;
  h[hD] = nz + lnz;
  h[hP] = kHeader;
  h[hLp] = kHeader + n;
  h[hLi] = kHeader + 2 * n + 1;
  const int* counts = IKEEP + 2 * n;
  for (int k = 0; k < n; ++k) f.P[k] = IKEEP[k] & kIndexMask;  // (IKEEP's flags off)
  f.Lp[0] = 0;
  for (int k = 0; k < n; ++k) f.Lp[k + 1] = f.Lp[k] + counts[k];
  return f;
}

// The permuted upper triangle C of the triplets by a counting sort on the
// column (duplicates kept: the numeric phase scatter-adds them). pinv: N ints
// of scratch. Returns max |a_ij| (the scale of the backward-error bound), or
// NaN when an entry is not finite.
double permute_upper(const Factors& f, int nz, const int* IRN, const int* ICN, const double* A, int* pinv) {
  const int n = f.n;
  for (int k = 0; k < n; ++k) pinv[f.P[k]] = k;
  std::fill(f.Lnz, f.Lnz + n, 0);
  for (int t = 0; t < nz; ++t) {
    const int i = pinv[IRN[t] - 1], j = pinv[ICN[t] - 1];
    ++f.Lnz[std::max(i, j)];
  }
  f.Cp[0] = 0;
  for (int k = 0; k < n; ++k) {
    f.Cp[k + 1] = f.Cp[k] + f.Lnz[k];
    f.Lnz[k] = f.Cp[k];
  }
  double amax = 0.0;
  bool finite = true;
  for (int t = 0; t < nz; ++t) {
    const int i = pinv[IRN[t] - 1], j = pinv[ICN[t] - 1];
    const int q = f.Lnz[std::max(i, j)]++;
    f.Ci[q] = std::min(i, j);
    f.Cx[q] = A[t];
    amax = std::max(amax, std::fabs(A[t]));
    finite = finite && std::isfinite(A[t]);
  }
  return finite ? amax : std::numeric_limits<double>::quiet_NaN();
}

enum class Numeric { Ok, Singular, ExactZero };

// Step k's symbolic part: column k of C scattered into Y, and the pattern of
// row k of L (the elimination-tree paths from the column's entries) in
// pattern[top..n), in topological order. Returns top.
int scatter_row(const Factors& f, int k, const int* parent, int* flag, int* pattern) {
  int top = f.n;
  flag[k] = k;
  f.Lnz[k] = 0;
  for (int q = f.Cp[k]; q < f.Cp[k + 1]; ++q) {
    int i = f.Ci[q];
    f.Y[i] += f.Cx[q];
    int len = 0;
    for (; flag[i] != k; i = parent[i]) {
      pattern[len++] = i;
      flag[i] = k;
    }
    while (len > 0) pattern[--top] = pattern[--len];
  }
  return top;
}

// Up-looking LDL' (Davis, LDL: ldl_numeric), row k of L at step k, with the
// pivot tests (a) and (b) of kkt_ldl.hpp. parent: the elimination tree;
// flag, pattern: N ints of scratch each. Singular / ExactZero: INFO(1) = -5,
// INFO(2) the step, *zero_at the vertex; ExactZero when the pivot was an exact
// zero that nothing was summed into (d_k = s_k = 0).
Numeric ldl_numeric(const Factors& f, const int* parent, int* flag, int* pattern, double u, double amax,
                    int* INFO, int* zero_at, int* negative) {
  const int n = f.n;
  const double growth_max = amax / u;  // bound on diag(|L||D||L'|)
  // d_k carries an absolute rounding error of about m eps s_k (m terms): below
  // 16 m eps s_k its value is noise. A raised pivtol (IncreaseQuality)
  // tightens the test to u^2 s_k.
  const double eps16 = 16.0 * std::numeric_limits<double>::epsilon();
  const double zero_u = u * u;
  double* Y = f.Y;
  *negative = 0;
  std::fill(Y, Y + n, 0.0);
  for (int k = 0; k < n; ++k) {
    int top = scatter_row(f, k, parent, flag, pattern);
    // Row k's values, and d_k with s_k = |a_kk| + sum |l_ki y_i| over the terms subtracted.
    double dk = Y[k];
    double sk = std::fabs(dk);
    const int top_k = top;  // n - top_k terms are subtracted from a_kk
    Y[k] = 0.0;
    for (; top < n; ++top) {
      const int i = pattern[top];
      const double yi = Y[i];
      Y[i] = 0.0;
      const int q2 = f.Lp[i] + f.Lnz[i];
      for (int q = f.Lp[i]; q < q2; ++q) Y[f.Li[q]] -= f.Lx[q] * yi;
      const double lki = yi / f.D[i];
      dk -= lki * yi;
      sk += std::fabs(lki * yi);
      f.Li[q2] = k;
      f.Lx[q2] = lki;
      ++f.Lnz[i];
    }
    if (!(sk <= growth_max)) {  // an earlier pivot was too small (or NaN): (b) in the header
      stats().singular_growth.fetch_add(1, std::memory_order_relaxed);
      INFO[0] = -5;
      INFO[1] = k + 1;
      return Numeric::Singular;
    }
    const double zero_rel = std::max(eps16 * (n - top_k + 1), zero_u);
    if (!(std::fabs(dk) > zero_rel * sk)) {  // zero up to rounding: (a) in the header
      INFO[0] = -5;
      INFO[1] = k + 1;
      *zero_at = f.P[k];
      if (dk == 0.0 && sk == 0.0) return Numeric::ExactZero;
      stats().singular_cancel.fetch_add(1, std::memory_order_relaxed);
      return Numeric::Singular;
    }
    f.D[k] = dk;
    if (dk < 0) ++*negative;
  }
  return Numeric::Ok;
}

// One factorization in the order IKEEP holds. Returns true when it stopped at
// an exact zero pivot that nothing was summed into (d_k = s_k = 0): a zero
// diagonal that an order delaying it could have filled.
bool factor_once(int n, int nz, const int* IRN, const int* ICN, double* A, int* LA, int* IW, int* LIW,
                 const int* IKEEP, int* MAXFRT, int* IW1, const double* CNTL, int* INFO, int* zero_at) {
  for (int i = 0; i < 20; ++i) INFO[i] = 0;
  const int* parent = IKEEP + n;
  const int* counts = IKEEP + 2 * n;
  const std::int64_t lnz64 = lnz_of(n, counts);
  *MAXFRT = n;  // ma27cd's W: one permuted right-hand side
  if (!arrays_fit(Sizes::of(n, nz, lnz64), LA, LIW, INFO)) return false;
  const int lnz = static_cast<int>(lnz64);
  const Factors f = lay_out(n, nz, lnz, A, IW, IKEEP);
  int* flag = IW1;  // IW1 is Ipopt's 2N scratch
  int* pattern = IW1 + n;
  const double amax = permute_upper(f, nz, IRN, ICN, A, flag);
  if (std::isnan(amax)) {  // Inf / NaN from the callbacks: fatal, not "singular" (Ipopt would perturb on)
    INFO[0] = -1;
    return false;
  }
  const double u = std::clamp(CNTL[0], 1e-14, 0.5);
  int negative = 0;
  switch (ldl_numeric(f, parent, flag, pattern, u, amax, INFO, zero_at, &negative)) {
    case Numeric::Ok: break;
    case Numeric::Singular: return false;
    case Numeric::ExactZero: return true;
  }
  std::int64_t flops = 0;
  for (int k = 0; k < n; ++k) flops += std::int64_t(counts[k]) * counts[k];
  stats().factor_flops.fetch_add(flops, std::memory_order_relaxed);
  stats().factor_lnz.fetch_add(lnz, std::memory_order_relaxed);
  INFO[14] = negative;  // INFO(15): negative eigenvalues
  INFO[8] = lnz + n;    // NRLADU
  INFO[9] = lnz + 2 * n + 1;
  return false;
}

// A primal pivot was an exact zero: analyse again with the primals whose
// diagonal is exactly zero in this matrix delayed (written to IKEEP, which
// Ipopt keeps for every later ma27bd). False: nothing to gain (a dual, whose
// row is empty: the matrix is singular), or out of memory.
bool reanalyse(int n, int nz, const int* IRN, const int* ICN, const double* A, int* IKEEP, int zero_at) {
  const int p = dual_start(nz, IRN, ICN);
  if (zero_at >= p) return false;
  try {
    const std::vector<double> diag = diagonal_of(n, nz, IRN, ICN, A);
    std::vector<char> zero(n, 0);
    for (int v = 0; v < p; ++v) zero[v] = diag[v] == 0.0;
    if (!zero[zero_at]) return false;
    int info[20] = {}, nsteps = 1;
    double ops = 0;
    std::vector<int> ikeep(IKEEP, IKEEP + 3 * n);
    analyse(n, nz, IRN, ICN, ikeep.data(), &nsteps, info, &ops, &zero);
    if (info[0] != 0) return false;
    reorder(n, nz, IRN, ICN, A, ikeep.data());
    std::copy(ikeep.begin(), ikeep.end(), IKEEP);
    stats().reanalyses.fetch_add(1, std::memory_order_relaxed);
    return true;
  } catch (...) {
    return false;
  }
}
}  // namespace

void ma27bd(int* N, int* NZ, const int* IRN, const int* ICN, double* A, int* LA, int* IW, int* LIW,
            int* IKEEP, int* /*NSTEPS*/, int* MAXFRT, int* IW1, int* /*ICNTL*/, double* CNTL,
            int* INFO) {
  stats().factorizations.fetch_add(1, std::memory_order_relaxed);
  int zero_at = -1;
  try {
    reorder(*N, *NZ, IRN, ICN, A, IKEEP);
  } catch (...) {  // out of memory: fatal
    for (int i = 0; i < 20; ++i) INFO[i] = 0;
    INFO[0] = -1;
    return;
  }
  if (!factor_once(*N, *NZ, IRN, ICN, A, LA, IW, LIW, IKEEP, MAXFRT, IW1, CNTL, INFO, &zero_at)) return;
  // Once per call: a new order, then the factorization again (which may ask
  // for bigger arrays with -3 / -4: Ipopt then calls again, with this IKEEP).
  if (!reanalyse(*N, *NZ, IRN, ICN, A, IKEEP, zero_at)) {
    stats().singular_cancel.fetch_add(1, std::memory_order_relaxed);
    return;  // INFO(1) = -5 from factor_once
  }
  if (factor_once(*N, *NZ, IRN, ICN, A, LA, IW, LIW, IKEEP, MAXFRT, IW1, CNTL, INFO, &zero_at))
    stats().singular_cancel.fetch_add(1, std::memory_order_relaxed);
}

void ma27cd(int* N, double* A, int* /*LA*/, int* IW, int* /*LIW*/, double* W, int* /*MAXFRT*/,
            double* RHS, int* /*IW1*/, int* /*NSTEPS*/, int* /*ICNTL*/, double* /*CNTL*/) {
  stats().solves.fetch_add(1, std::memory_order_relaxed);
  const int n = *N;
  if (IW[hMagic] != kMagic || IW[hN] != n) return;  // no factors: Ipopt never does this
  const double* Lx = A + IW[hLx];
  const double* D = A + IW[hD];
  const int* P = IW + IW[hP];
  const int* Lp = IW + IW[hLp];
  const int* Li = IW + IW[hLi];
  double* y = W;  // MAXFRT = N doubles
  for (int k = 0; k < n; ++k) y[k] = RHS[P[k]];
  for (int j = 0; j < n; ++j) {  // L y = b (L stored by columns)
    const double yj = y[j];
    for (int q = Lp[j]; q < Lp[j + 1]; ++q) y[Li[q]] -= Lx[q] * yj;
  }
  for (int j = 0; j < n; ++j) y[j] /= D[j];
  for (int j = n - 1; j >= 0; --j) {  // L' x = y
    double yj = y[j];
    for (int q = Lp[j]; q < Lp[j + 1]; ++q) yj -= Lx[q] * y[Li[q]];
    y[j] = yj;
  }
  for (int k = 0; k < n; ++k) RHS[P[k]] = y[k];
}

void register_with_ipopt() {
  static std::once_flag once;
  std::call_once(once, [] { LSL_setMA27(&ma27ad, &ma27bd, &ma27cd, &ma27id); });
}

}  // namespace nmpc::kkt
