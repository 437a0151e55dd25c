// nmpcd's LDL' behind the MA27 interface (solver/kkt_ldl.hpp): called directly
// as Ipopt calls it, on KKT matrices of the OCP's shape, against a dense
// eigen-decomposition; then under Ipopt against MUMPS, and in two threads.
#include <catch2/catch.hpp>

#include <Eigen/Dense>

#include <algorithm>
#include <cmath>
#include <limits>
#include <random>
#include <thread>
#include <vector>

#include <coin/HSLLoader.h>

#include "solver/kkt_ldl.hpp"
#include "solver/mpc.hpp"

using namespace nmpc;

namespace {

// A symmetric matrix as Ipopt hands it over: 1-based triplets, one triangle
// (either, entry by entry), duplicates to be summed.
struct Triplets {
  int n = 0;
  std::vector<int> irn, icn;
  std::vector<double> val;
  void add(int i, int j, double v) {  // 0-based
    irn.push_back(i + 1);
    icn.push_back(j + 1);
    val.push_back(v);
  }
  Eigen::MatrixXd dense() const {
    Eigen::MatrixXd M = Eigen::MatrixXd::Zero(n, n);
    for (std::size_t t = 0; t < val.size(); ++t) {
      const int i = irn[t] - 1, j = icn[t] - 1;
      M(i, j) += val[t];
      if (i != j) M(j, i) += val[t];
    }
    return M;
  }
};

// Ipopt's Ma27TSolverInterface protocol: ad once, bd with A(1..NZ) refilled
// after every -3/-4 (arrays grown by 2 x INFO(2)), cd per right-hand side.
struct Ma27 {
  int icntl[30];
  double cntl[5];
  int n = 0, nz = 0, nsteps = 0, maxfrt = 0, la = 0, liw = 0;
  std::vector<int> ikeep, iw;
  std::vector<double> a;
  int info[20] = {};
  int retries = 0;
  const Triplets* T = nullptr;

  int analyse(const Triplets& t, double la_factor = 5.0, double liw_factor = 5.0) {
    T = &t;
    kkt::ma27id(icntl, cntl);
    n = t.n;
    nz = static_cast<int>(t.val.size());
    liw = 2 * (2 * nz + 3 * n + 1);
    std::vector<int> iw_ad(liw), iw1(2 * n);
    ikeep.assign(3 * n, 0);
    int iflag = 0;
    double ops = 0;
    kkt::ma27ad(&n, &nz, t.irn.data(), t.icn.data(), iw_ad.data(), &liw, ikeep.data(), iw1.data(),
                &nsteps, &iflag, icntl, cntl, info, &ops);
    la = std::max(nz, static_cast<int>(la_factor * info[4]));
    liw = static_cast<int>(liw_factor * info[5]);
    return info[0];
  }
  // Returns INFO(1) of the last ma27bd.
  int factor(const std::vector<double>& values, double pivtol = 1e-8) {
    cntl[0] = pivtol;
    retries = 0;
    for (;;) {
      a.assign(std::max(la, 1), std::numeric_limits<double>::quiet_NaN());
      iw.assign(std::max(liw, 1), -7);
      std::copy(values.begin(), values.end(), a.begin());
      std::vector<int> iw1(2 * n);
      kkt::ma27bd(&n, &nz, T->irn.data(), T->icn.data(), a.data(), &la, iw.data(), &liw, ikeep.data(),
                  &nsteps, &maxfrt, iw1.data(), icntl, cntl, info);
      if (info[0] == -3) {
        liw = 2 * info[1];
        la = 2 * la;
      } else if (info[0] == -4) {
        la = 2 * info[1];
        liw = 2 * liw;
      } else {
        return info[0];
      }
      ++retries;
    }
  }
  Eigen::VectorXd solve(const Eigen::VectorXd& b) {
    Eigen::VectorXd x = b;
    std::vector<double> w(std::max(maxfrt, 1));
    std::vector<int> iw1(std::max(nsteps, 1));
    double cntl_copy[5];
    std::copy(cntl, cntl + 5, cntl_copy);
    kkt::ma27cd(&n, a.data(), &la, iw.data(), &liw, w.data(), &maxfrt, x.data(), iw1.data(), &nsteps,
                icntl, cntl_copy);
    for (int i = 0; i < 5; ++i) REQUIRE(cntl_copy[i] == cntl[i]);  // the 12th argument is never written
    return x;
  }
};

// KKT of a multiple-shooting OCP as Ipopt orders it: [x | s | y_c | y_d].
// Stages k = 0..N-1 with (x_k, u_k) blocks, x_N; dynamics rows
// A_k x_k + B_k u_k - x_{k+1} (equalities), obstacle-like inequality rows
// g(x_k) - s = 0 on two state components (Ipopt's slacks s, with Sigma_s).
struct KktShape {
  int N = 6, nx = 3, nu = 2, n_ineq_per_stage = 1;
  double delta_c = 0.0;      // -delta_c on the dual diagonal (0: structurally present, value 0)
  double hess_shift = 0.5;   // added to the primal diagonal
  bool indefinite = false;   // random indefinite stage Hessians
  int zero_rows = 0;         // dynamics rows with an all-zero Jacobian row (rank deficiency)
  // Many-obstacle shape: every inequality row also has nmpcd's soft slack
  // (coupling 1e-6, bound barrier Sigma), and Sigma_s of a row is drawn
  // log-uniformly from [1e-12, 1e10] (inactive ... active rows); 0: 0.1..1.1.
  bool soft_slacks = false;
  bool sigma_spread = false;
  // >= 0: this fraction of rows active (Sigma_s 1e10), the rest inactive (1e-7: with only
  // inactive rows max|a_ij| ~ 1, and 1e-12 would fail the growth test, as it should)
  double active_fraction = -1;
};

struct Kkt {
  Triplets T;
  int n_primal = 0, n_dual = 0;
};

Kkt make_kkt(const KktShape& sh, unsigned seed) {
  std::mt19937 rng(seed);
  std::uniform_real_distribution<double> U(-1.0, 1.0);
  std::bernoulli_distribution coin(0.5);
  const int nz_blk = sh.nx + sh.nu;
  const int n_x = sh.N * nz_blk + sh.nx;
  const int n_s = sh.N * sh.n_ineq_per_stage;
  const int n_soft = sh.soft_slacks ? n_s : 0;  // nmpcd's slacks: primal variables after x_N
  const int m_c = sh.N * sh.nx;
  const int m_d = n_s;
  Kkt K;
  K.n_primal = n_x + n_soft + n_s;
  K.n_dual = m_c + m_d;
  Triplets& T = K.T;
  T.n = K.n_primal + K.n_dual;
  // One triangle, chosen entry by entry; some entries split in two (duplicates).
  auto put = [&](int i, int j, double v) {
    if (i != j && coin(rng)) std::swap(i, j);
    if (coin(rng)) {
      const double f = U(rng);
      T.add(i, j, f * v);
      T.add(i, j, (1 - f) * v);
    } else {
      T.add(i, j, v);
    }
  };
  // Stage Hessian blocks (dense per stage), W + Sigma.
  for (int k = 0; k <= sh.N; ++k) {
    const int b = k * nz_blk, sz = k < sh.N ? nz_blk : sh.nx;
    Eigen::MatrixXd H(sz, sz);
    for (int i = 0; i < sz; ++i)
      for (int j = 0; j <= i; ++j) H(i, j) = H(j, i) = U(rng);
    if (!sh.indefinite) H = H * H.transpose();
    H += sh.hess_shift * Eigen::MatrixXd::Identity(sz, sz);
    for (int i = 0; i < sz; ++i)
      for (int j = 0; j <= i; ++j) put(b + i, b + j, H(i, j));
  }
  const int s0 = n_x + n_soft;  // Ipopt's slacks
  std::vector<double> sigma(n_s);
  for (int i = 0; i < n_s; ++i) {
    sigma[i] = 0.1 + std::fabs(U(rng));
    if (sh.sigma_spread) sigma[i] = std::pow(10.0, -12.0 + 22.0 * (0.5 + 0.5 * U(rng)));
    if (sh.active_fraction >= 0) sigma[i] = 0.5 + 0.5 * U(rng) < sh.active_fraction ? 1e10 : 1e-7;
    put(s0 + i, s0 + i, sigma[i]);  // Sigma_s
  }
  for (int i = 0; i < n_soft; ++i)  // a soft slack's bound: at it where the row is active
    put(n_x + i, n_x + i, sigma[i] > 1.0 ? 1e8 * (1.0 + std::fabs(U(rng))) : 1e-6);
  // Dynamics rows.
  const int yc = K.n_primal, yd = yc + m_c;
  for (int k = 0; k < sh.N; ++k) {
    for (int r = 0; r < sh.nx; ++r) {
      const int row = yc + k * sh.nx + r;
      const bool zero = k * sh.nx + r < sh.zero_rows;
      for (int c = 0; c < nz_blk; ++c) put(row, k * nz_blk + c, zero ? 0.0 : U(rng));
      put(row, (k + 1) * nz_blk + r, zero ? 0.0 : -1.0);
      put(row, row, -sh.delta_c);
    }
  }
  // Inequality rows on (x_{k+1}[0], x_{k+1}[1]) with slack -1.
  for (int k = 0; k < sh.N; ++k) {
    for (int j = 0; j < sh.n_ineq_per_stage; ++j) {
      const int row = yd + k * sh.n_ineq_per_stage + j;
      put(row, (k + 1) * nz_blk + 0, U(rng));
      put(row, (k + 1) * nz_blk + 1, U(rng));
      put(row, s0 + k * sh.n_ineq_per_stage + j, -1.0);
      if (sh.soft_slacks) put(row, n_x + k * sh.n_ineq_per_stage + j, 1e-6);
      put(row, row, -sh.delta_c);
    }
  }
  return K;
}

struct Oracle {
  int negative = 0, zero = 0;
  double min_abs = 0, max_abs = 0;
};
Oracle eigen_inertia(const Eigen::MatrixXd& M) {
  Eigen::SelfAdjointEigenSolver<Eigen::MatrixXd> es(M);
  const Eigen::VectorXd& ev = es.eigenvalues();
  Oracle o;
  o.max_abs = ev.cwiseAbs().maxCoeff();
  o.min_abs = ev.cwiseAbs().minCoeff();
  for (int i = 0; i < ev.size(); ++i) {
    if (std::fabs(ev[i]) <= 1e-10 * o.max_abs) ++o.zero;
    else if (ev[i] < 0) ++o.negative;
  }
  return o;
}

double rel_residual(const Eigen::MatrixXd& M, const Eigen::VectorXd& x, const Eigen::VectorXd& b) {
  return (M * x - b).norm() / (M.norm() * x.norm() + b.norm());
}

}  // namespace

TEST_CASE("KKT LDL': exact inertia and small residual on OCP-shaped KKT matrices") {
  const bool indefinite = GENERATE(false, true);
  const double delta_c = GENERATE(0.0, 1e-8);
  INFO("indefinite Hessian blocks: " << indefinite << ", delta_c " << delta_c);
  int factored = 0, singular = 0;
  for (unsigned seed = 1; seed <= 40; ++seed) {
    KktShape sh;
    sh.N = 3 + seed % 8;
    sh.n_ineq_per_stage = seed % 3;
    sh.indefinite = indefinite;
    sh.delta_c = delta_c;
    const Kkt K = make_kkt(sh, seed);
    const Eigen::MatrixXd M = K.T.dense();
    const Oracle o = eigen_inertia(M);
    Ma27 f;
    REQUIRE(f.analyse(K.T) == 0);
    const int rc = f.factor(K.T.val);
    INFO("seed " << seed << " n " << K.T.n << " eigen: " << o.negative << " negative, " << o.zero
                 << " zero, min |ev| " << o.min_abs);
    if (rc == -5 || rc == 3) {  // reported singular: only allowed where it is nearly so, or indefinite
      ++singular;
      CHECK((indefinite || o.zero > 0));
      continue;
    }
    REQUIRE(rc == 0);
    REQUIRE(o.zero == 0);
    ++factored;
    CHECK(f.info[14] == o.negative);
    // Positive definite Hessian blocks: the inertia is (n_primal, n_dual, 0).
    if (!indefinite) CHECK(f.info[14] == K.n_dual);
    Eigen::VectorXd b = Eigen::VectorXd::LinSpaced(K.T.n, -1.0, 2.0);
    const Eigen::VectorXd x = f.solve(b);
    CHECK(rel_residual(M, x, b) < 1e-12);
  }
  if (!indefinite) CHECK(singular == 0);
  CHECK(factored >= 30);
}

namespace {
Oracle scaled_inertia(const Eigen::MatrixXd& M) {  // same inertia (Sylvester), far less spread
  const Eigen::VectorXd S = M.cwiseAbs().rowwise().maxCoeff().cwiseMax(1e-300).cwiseSqrt().cwiseInverse();
  return eigen_inertia(S.asDiagonal() * M * S.asDiagonal());
}
std::int64_t lnz_of(const Ma27& f) {
  std::int64_t s = 0;
  for (int k = 0; k < f.n; ++k) s += f.ikeep[2 * f.n + k];
  return s;
}
}  // namespace

TEST_CASE("KKT LDL': many inequality rows per node, Sigma_s from 1e-12 to 1e10, soft slacks: exact inertia") {
  const bool indefinite = GENERATE(false, true);
  const double delta_c = GENERATE(0.0, 1e-8);
  INFO("indefinite Hessian blocks: " << indefinite << ", delta_c " << delta_c);
  int factored = 0, ambiguous = 0;
  const std::int64_t re0 = kkt::stats().reorders;
  for (unsigned seed = 1; seed <= 24; ++seed) {
    KktShape sh;
    sh.N = 2 + seed % 4;
    sh.n_ineq_per_stage = 4 + (seed * 7) % 17;
    sh.soft_slacks = true;
    sh.sigma_spread = true;
    sh.indefinite = indefinite;
    sh.delta_c = delta_c;
    const Kkt K = make_kkt(sh, 100 + seed);
    const Eigen::MatrixXd M = K.T.dense();
    const Oracle o = scaled_inertia(M);
    Ma27 f;
    REQUIRE(f.analyse(K.T) == 0);
    const int rc = f.factor(K.T.val);
    INFO("seed " << seed << " n " << K.T.n << " eigen (scaled): " << o.negative << " negative, " << o.zero
                 << " zero");
    if (rc == -5) {
      CHECK(indefinite);
      continue;
    }
    REQUIRE(rc == 0);
    ++factored;
    if (!indefinite) CHECK(f.info[14] == K.n_dual);  // exact: the Hessian blocks are positive definite
    const Eigen::VectorXd b = Eigen::VectorXd::LinSpaced(K.T.n, -1.0, 2.0);
    CHECK(rel_residual(M, f.solve(b), b) < 1e-12);
    // 22 decades of Sigma_s: even scaled, a dense eigensolver cannot always tell
    // the smallest eigenvalues from zero. Those matrices are not compared.
    if (o.zero > 0) {
      ++ambiguous;
      continue;
    }
    CHECK(f.info[14] == o.negative);
  }
  INFO(factored << " factored, " << ambiguous << " beyond the dense oracle");
  CHECK(factored >= (indefinite ? 12 : 24));
  CHECK(factored - ambiguous >= factored / 2);
  CHECK(kkt::stats().reorders > re0);  // the values put some rows early
}

TEST_CASE("KKT LDL': inactive inequality rows go before their node's primals, active ones after: nnz(L)") {
  // Inactive rows (Sigma_s 1e-12) pass the early-pivot test: each adds its
  // four entries (s, soft slack -> row, row -> x_k[0], x_k[1]), so nnz(L)
  // grows linearly with the rows per node. Active rows (Sigma_s 1e10, soft
  // slack at its bound) fail it and wait for the node's states: a clique.
  auto run = [](int rows, double active, std::int64_t* lnz) {
    KktShape sh;
    sh.N = 6;
    sh.n_ineq_per_stage = rows;
    sh.soft_slacks = true;
    sh.active_fraction = active;
    const Kkt K = make_kkt(sh, 77);
    Ma27 f;
    REQUIRE(f.analyse(K.T) == 0);
    REQUIRE(f.factor(K.T.val) == 0);
    const Eigen::MatrixXd M = K.T.dense();
    // Positive definite Hessian blocks and full-rank rows: the inertia is
    // (n_primal, n_dual, 0) exactly (Sigma 1e-7 .. 1e10 is beyond the dense
    // oracle even scaled: it counts 30 or 194 negatives of 198 here).
    CHECK(f.info[14] == K.n_dual);
    const Eigen::VectorXd b = Eigen::VectorXd::LinSpaced(K.T.n, 1.0, -1.0);
    CHECK(rel_residual(M, f.solve(b), b) < 1e-12);
    *lnz = lnz_of(f);
  };
  std::int64_t few = 0, many = 0, many_active = 0, mixed = 0;
  run(3, 0.0, &few);
  run(30, 0.0, &many);
  run(30, 1.0, &many_active);
  run(30, 0.1, &mixed);
  INFO("nnz(L): 3 rows " << few << ", 30 inactive " << many << ", 30 active " << many_active << ", 10 % active "
                         << mixed);
  CHECK(many - few <= 4 * 27 * 6);
  CHECK(many_active - many >= 6 * 30 * 29 / 2);
  CHECK(mixed < many_active / 2);
}

TEST_CASE("KKT LDL': a rank-deficient Jacobian is reported singular, and delta_c repairs it") {
  KktShape sh;
  sh.N = 5;
  sh.zero_rows = 2;  // two multiplier rows with no entries but the zero diagonal
  const Kkt K = make_kkt(sh, 7);
  REQUIRE(eigen_inertia(K.T.dense()).zero == 2);
  Ma27 f;
  REQUIRE(f.analyse(K.T) == 0);
  const int rc = f.factor(K.T.val);
  CHECK((rc == -5 || rc == 3));
  // Ipopt's answer: -delta_c on the multiplier diagonal. Same structure.
  sh.delta_c = 1e-8;
  const Kkt Kc = make_kkt(sh, 7);
  REQUIRE(Kc.T.irn == K.T.irn);
  REQUIRE(f.factor(Kc.T.val) == 0);
  const Eigen::MatrixXd M = Kc.T.dense();
  CHECK(f.info[14] == eigen_inertia(M).negative);
  CHECK(f.info[14] == Kc.n_dual);
  const Eigen::VectorXd b = Eigen::VectorXd::Ones(Kc.T.n);
  CHECK(rel_residual(M, f.solve(b), b) < 1e-10);
}

TEST_CASE("KKT LDL': a primal with a zero diagonal gets a new order once, then factors") {
  // Like a terminal state that no cost weighs: zero Hessian diagonal, coupled
  // (structurally) to the other terminal states, with values only in its
  // dynamics row (-1). AMD may pivot on it before its row has formed a
  // pivot; ma27bd then orders again with it delayed, keeps that in IKEEP.
  KktShape sh;
  sh.N = 6;
  Kkt K = make_kkt(sh, 5);
  const int last_state = sh.N * (sh.nx + sh.nu) + sh.nx - 1;  // x_N's last component
  int zeroed = 0;
  for (std::size_t t = 0; t < K.T.val.size(); ++t) {
    const int i = K.T.irn[t] - 1, j = K.T.icn[t] - 1;
    if ((i == last_state || j == last_state) && i < K.n_primal && j < K.n_primal) {
      K.T.val[t] = 0.0;  // its whole Hessian row and column
      ++zeroed;
    }
  }
  REQUIRE(zeroed >= 3);
  const Eigen::MatrixXd M = K.T.dense();
  const Oracle o = eigen_inertia(M);
  REQUIRE(o.zero == 0);  // nonsingular: the dynamics row pins it
  Ma27 f;
  REQUIRE(f.analyse(K.T) == 0);
  const std::vector<int> ikeep0 = f.ikeep;
  const std::int64_t re0 = kkt::stats().reanalyses;
  REQUIRE(f.factor(K.T.val) == 0);
  CHECK(f.info[14] == o.negative);
  CHECK(f.info[14] == K.n_dual);
  const Eigen::VectorXd b = Eigen::VectorXd::LinSpaced(K.T.n, -2.0, 1.0);
  CHECK(rel_residual(M, f.solve(b), b) < 1e-12);
  INFO("reanalyses: " << kkt::stats().reanalyses - re0);
  // With this seed AMD does put it before its row: one new order, and the next matrix needs none.
  REQUIRE(f.ikeep != ikeep0);
  CHECK(kkt::stats().reanalyses - re0 == 1);
  REQUIRE(f.factor(K.T.val) == 0);
  CHECK(kkt::stats().reanalyses - re0 == 1);
  // A dual with an empty row is not helped by any order: singular, IKEEP unchanged.
  KktShape sd;
  sd.N = 4;
  sd.zero_rows = 1;
  const Kkt D = make_kkt(sd, 9);
  Ma27 g;
  REQUIRE(g.analyse(D.T) == 0);
  const std::int64_t re1 = kkt::stats().reanalyses;
  CHECK(g.factor(D.T.val) == -5);
  CHECK(kkt::stats().reanalyses == re1);  // (ma27bd's reorder of the inequality rows may change IKEEP)
}

TEST_CASE("KKT LDL': a singular primal block is reported, not given a sign") {
  // A 2x2 [0 0; 0 1] and a 3x3 of rank 2: both must come back singular.
  Triplets a;
  a.n = 2;
  a.add(0, 0, 0.0);
  a.add(1, 1, 1.0);
  Ma27 f;
  REQUIRE(f.analyse(a) == 0);
  CHECK(f.factor(a.val) == -5);
  Triplets b;  // v v' + w w' with v = (1, 2, 3), w = (1, 0, -1)
  b.n = 3;
  const double v[3] = {1, 2, 3}, w[3] = {1, 0, -1};
  for (int i = 0; i < 3; ++i)
    for (int j = 0; j <= i; ++j) b.add(i, j, v[i] * v[j] + w[i] * w[j]);
  REQUIRE(f.analyse(b) == 0);
  CHECK(f.factor(b.val) == -5);
}

TEST_CASE("KKT LDL': a pivot too small for static pivoting is reported singular, delta_w repairs it") {
  // [eps 1; 1 0] is well conditioned (eigenvalues ~ +-1) but a 1x1 LDL' in
  // the order primal, dual makes d_1 = -1/eps: growth 1/eps over max|a_ij|.
  // Reported singular (Ipopt then raises delta_c, then delta_w), never a count.
  Triplets t;
  t.n = 2;
  t.add(0, 0, 1e-12);
  t.add(1, 0, 1.0);
  t.add(1, 1, 0.0);
  Ma27 f;
  REQUIRE(f.analyse(t) == 0);
  CHECK(f.factor(t.val, 1e-8) == -5);
  // With Ipopt's delta_w = 1e-4 the growth is 1e4 < 1/pivtol: factored, inertia (1, 1).
  REQUIRE(f.factor({1e-4, 1.0, 0.0}, 1e-8) == 0);
  CHECK(f.info[14] == 1);
  // A raised pivtol (Ipopt's IncreaseQuality, up to 1e-4) makes the test stricter.
  CHECK(f.factor({1e-4, 1.0, 0.0}, 1e-3) == -5);
}

TEST_CASE("KKT LDL': bad input gets a code Ipopt treats as fatal, not as singular") {
  Triplets t;  // an index out of range: MA27's +1
  t.n = 2;
  t.add(0, 0, 1.0);
  t.add(2, 0, 1.0);
  Ma27 f;
  CHECK(f.analyse(t) == 1);
  Triplets u;  // a NaN value (a callback gone wrong): fatal, else Ipopt would perturb on and on
  u.n = 2;
  u.add(0, 0, 1.0);
  u.add(1, 0, 1.0);
  u.add(1, 1, 1.0);
  REQUIRE(f.analyse(u) == 0);
  CHECK(f.factor({1.0, std::nan(""), 1.0}) == -1);
  CHECK(f.factor({1.0, 2.0, 1.0}) == 0);  // [1 2; 2 1]: eigenvalues 3, -1
  CHECK(f.info[14] == 1);
}

TEST_CASE("KKT LDL': short arrays get -3 / -4 with the size needed, then succeed") {
  KktShape sh;
  sh.N = 8;
  const Kkt K = make_kkt(sh, 3);
  Ma27 full;
  REQUIRE(full.analyse(K.T) == 0);
  REQUIRE(full.factor(K.T.val) == 0);
  REQUIRE(full.retries == 0);
  // Start with LA = NZ and LIW far too short, as a too-small init factor would.
  Ma27 f;
  REQUIRE(f.analyse(K.T) == 0);
  f.la = f.nz;
  f.liw = 10;
  // First call by hand to see the codes.
  {
    f.cntl[0] = 1e-8;
    std::vector<double> a(f.la);
    std::copy(K.T.val.begin(), K.T.val.end(), a.begin());
    std::vector<int> iw(f.liw), iw1(2 * f.n);
    kkt::ma27bd(&f.n, &f.nz, K.T.irn.data(), K.T.icn.data(), a.data(), &f.la, iw.data(), &f.liw,
                f.ikeep.data(), &f.nsteps, &f.maxfrt, iw1.data(), f.icntl, f.cntl, f.info);
    CHECK(f.info[0] == -3);
    CHECK(f.info[1] > 10);
  }
  REQUIRE(f.factor(K.T.val) == 0);
  CHECK(f.retries >= 2);  // -3 then -4 (A was exactly NZ)
  CHECK(f.info[14] == full.info[14]);
  const Eigen::VectorXd b = Eigen::VectorXd::LinSpaced(K.T.n, 1.0, 3.0);
  CHECK((f.solve(b) - full.solve(b)).norm() == Approx(0.0).margin(1e-12));
}

TEST_CASE("KKT LDL': the negative count falls monotonically to m as delta_w grows") {
  // Near-singular KKT: indefinite Hessian blocks shifted down until the
  // reduced Hessian has negative curvature; Ipopt's remedy is delta_w I on
  // the primal block.
  KktShape sh;
  sh.N = 6;
  sh.indefinite = true;
  sh.hess_shift = -2.0;
  sh.delta_c = 0.0;
  const Kkt K = make_kkt(sh, 11);
  Triplets T = K.T;  // + delta_w I on the primal block: appended duplicates, as in a SumSymMatrix
  for (int i = 0; i < K.n_primal; ++i) T.add(i, i, 0.0);
  const std::size_t nz0 = K.T.val.size();
  Ma27 f;
  REQUIRE(f.analyse(T) == 0);  // once: the structure does not change with delta_w
  int last = std::numeric_limits<int>::max(), successes = 0, first = -1;
  for (double dw = 1e-4; dw < 1e3; dw *= 2.0) {
    for (int i = 0; i < K.n_primal; ++i) T.val[nz0 + i] = dw;
    const int rc = f.factor(T.val);
    const Oracle o = eigen_inertia(T.dense());
    INFO("delta_w " << dw << " eigen negative " << o.negative << " zero " << o.zero);
    if (rc != 0) {
      CHECK(o.min_abs < 1e-6 * o.max_abs);  // only where the matrix is nearly singular
      continue;
    }
    ++successes;
    CHECK(f.info[14] == o.negative);
    CHECK(f.info[14] <= last);
    if (first < 0) first = f.info[14];
    last = f.info[14];
  }
  CHECK(first > K.n_dual);  // the test starts with too many negatives
  CHECK(last == K.n_dual);
  CHECK(successes > 15);
}

// ---------------------------------------------------------------------------
// Under Ipopt.

namespace {
MpcSettings obstacle_settings(LinearSolver ls, int steps = 20) {
  MpcSettings s;
  s.budget_s = s.first_budget_s = std::numeric_limits<double>::infinity();
  s.ocp.steps = steps;
  s.ocp.dt_s = 0.25;
  s.ocp.Q = {3, 2, 0.5};
  s.ocp.R = {4, 5};
  s.solver.linear_solver = ls;
  return s;
}
struct Trace {
  std::vector<int> iterations;
  std::vector<double> v, omega, cost;
  std::vector<TickStatus> status;
};
// Closed loop on the predicted plant with a small push every tick.
const std::vector<Obstacle> kThree = {{2.5, 0.0, 0.3}, {3.0, -1.0, 0.2}, {1.5, -0.5, 0.25}};
// kThree and 17 more scattered around the route (some within reach of it);
// near: all within ~1.5 m of the start (reachable at N = 10).
std::vector<Obstacle> many_obstacles(bool near = false) {
  std::vector<Obstacle> o = kThree;
  std::mt19937 rng(4242);
  std::uniform_real_distribution<double> ux(near ? 0.0 : 0.0, near ? 2.6 : 5.0), uy(near ? 0.0 : -3.5, near ? 3.0 : 2.5);
  while (o.size() < 20) {
    const Obstacle c{ux(rng), uy(rng), 0.15};
    if (std::hypot(c.x - 1.15, c.y - 1.55) < 0.8 || std::hypot(c.x - 3.8, c.y + 2.0) < 0.8) continue;
    o.push_back(c);
  }
  return o;
}
Trace closed_loop(LinearSolver ls, double gx, int ticks, const std::vector<Obstacle>& obstacles = kThree,
                  int steps = 20) {
  MpcController mpc(obstacle_settings(ls, steps), std::make_shared<GoalReference>(gx, -2.0, -1.5), obstacles);
  double pose[3] = {1.15, 1.55, 0.02};
  Trace tr;
  for (int k = 0; k < ticks; ++k) {
    const TickResult r = mpc.tick(0.25 * k, pose);
    tr.iterations.push_back(r.solve.iterations);
    tr.v.push_back(r.command.v);
    tr.omega.push_back(r.command.omega);
    tr.cost.push_back(r.solve.cost);
    tr.status.push_back(r.status);
    const double* x1 = mpc.plan_state(1);
    pose[0] = x1[0] + 0.002 * std::sin(1.7 * k);
    pose[1] = x1[1] + 0.002 * std::cos(2.3 * k);
    pose[2] = x1[2] + 0.002 * std::sin(0.9 * k);
  }
  return tr;
}
}  // namespace

namespace {
// The closed loop with both solvers, nmpc's counters, and the comparison.
void same_as_mumps(const std::vector<Obstacle>& obstacles, int steps, int max_singular, double same_fraction) {
  const Trace m = closed_loop(LinearSolver::Mumps, 3.8, 40, obstacles, steps);
  kkt::Stats& st = kkt::stats();
  const std::int64_t an0 = st.analyses, fa0 = st.factorizations, sg0 = st.singular_cancel + st.singular_growth,
                     sh0 = st.short_arrays, so0 = st.solves, ro0 = st.reorders;
  const Trace n = closed_loop(LinearSolver::Nmpc, 3.8, 40, obstacles, steps);
  int iterations = 0;
  for (int it : n.iterations) iterations += it;
  WARN(obstacles.size() << " obstacles, N = " << steps << ": nmpc over 40 ticks, " << iterations
                        << " iterations: " << st.analyses - an0 << " analyses, " << st.factorizations - fa0
                        << " factorizations, " << st.singular_cancel + st.singular_growth - sg0
                        << " reported singular, " << st.short_arrays - sh0 << " short-array retries, "
                        << st.solves - so0 << " solves, " << st.reorders - ro0 << " reorders, nnz(L) "
                        << st.last_lnz.load() << " (n " << st.last_n.load() << ")");
  CHECK(st.singular_cancel + st.singular_growth - sg0 <= max_singular);
  int same_iters = 0, worst_iter_diff = 0;
  double worst_cmd = 0, worst_cost = 0;
  for (std::size_t k = 0; k < m.v.size(); ++k) {
    CHECK(n.status[k] == m.status[k]);
    worst_cmd = std::max({worst_cmd, std::fabs(n.v[k] - m.v[k]), std::fabs(n.omega[k] - m.omega[k])});
    worst_cost = std::max(worst_cost, std::fabs(n.cost[k] - m.cost[k]) / (1.0 + std::fabs(m.cost[k])));
    worst_iter_diff = std::max(worst_iter_diff, std::abs(n.iterations[k] - m.iterations[k]));
    same_iters += std::abs(n.iterations[k] - m.iterations[k]) <= 1;
  }
  INFO("worst |du| " << worst_cmd << ", worst relative cost " << worst_cost << ", worst iteration difference "
                     << worst_iter_diff << ", ticks within +-1: " << same_iters << " / " << m.v.size());
  CHECK(worst_cmd < 1e-6);
  CHECK(worst_cost < 1e-8);
  CHECK(same_iters >= static_cast<int>(same_fraction * m.v.size()));
  WARN("nmpc vs mumps: worst |du| " << worst_cmd << ", worst relative cost " << worst_cost
                                    << ", ticks with iterations within +-1: " << same_iters << " / "
                                    << m.v.size() << " (worst difference " << worst_iter_diff << ")");
}
}  // namespace

TEST_CASE("Ipopt with nmpc's LDL' reaches MUMPS's optimum in the same iterations") {
  same_as_mumps(kThree, 20, 0, 0.95);  // measured: none reported singular on this loop
}

TEST_CASE("Ipopt with nmpc's LDL' reaches MUMPS's optimum with 20 obstacles") {
  same_as_mumps(many_obstacles(), 20, 0, 0.95);
}

namespace {
// Every matrix Ipopt sends, checked against the dense eigenvalue count: a
// wrapper registered in place of ma27bd for one closed loop.
struct Sent {
  int factorizations = 0, checked = 0, wrong = 0, ambiguous = 0, singular = 0;
  int n = 0, nz = 0, duplicates = 0, upper = 0, lower = 0, diagonal = 0, zero_diagonal_rows = 0;
  double min_gap = std::numeric_limits<double>::infinity();  // min |eigenvalue| / max |eigenvalue|, scaled
};
Sent g_sent;  // test only; the wrapper runs in this thread
// The dense oracle is slow (an eigendecomposition per matrix, ~10x slower under the
// sanitizers): the first kDenseChecks matrices are checked.
#ifdef NMPC_SANITIZED
constexpr int kDenseChecks = 15;
#else
constexpr int kDenseChecks = 60;
#endif
void checking_ma27bd(int* N, int* NZ, const int* IRN, const int* ICN, double* A, int* LA, int* IW, int* LIW,
                     int* IKEEP, int* NSTEPS, int* MAXFRT, int* IW1, int* ICNTL, double* CNTL, int* INFO) {
  Triplets t;
  t.n = *N;
  t.irn.assign(IRN, IRN + *NZ);
  t.icn.assign(ICN, ICN + *NZ);
  t.val.assign(A, A + *NZ);
  kkt::ma27bd(N, NZ, IRN, ICN, A, LA, IW, LIW, IKEEP, NSTEPS, MAXFRT, IW1, ICNTL, CNTL, INFO);
  ++g_sent.factorizations;
  if (g_sent.factorizations == 1) {  // what the structure looks like
    g_sent.n = *N;
    g_sent.nz = *NZ;
    std::vector<std::pair<int, int>> e;
    for (int k = 0; k < *NZ; ++k) {
      const int i = IRN[k], j = ICN[k];
      g_sent.upper += i < j;
      g_sent.lower += i > j;
      g_sent.diagonal += i == j;
      e.emplace_back(std::min(i, j), std::max(i, j));
    }
    std::sort(e.begin(), e.end());
    g_sent.duplicates = static_cast<int>(e.size() - (std::unique(e.begin(), e.end()) - e.begin()));
    std::vector<char> has_diag(*N, 0);
    for (int k = 0; k < *NZ; ++k)
      if (IRN[k] == ICN[k]) has_diag[IRN[k] - 1] = 1;
    g_sent.zero_diagonal_rows = static_cast<int>(std::count(has_diag.begin(), has_diag.end(), 0));
  }
  if (INFO[0] == -5) ++g_sent.singular;
  if (INFO[0] != 0 || g_sent.checked >= kDenseChecks) return;
  // Barrier terms spread the eigenvalues over ~13 decades, beyond what a
  // dense eigensolver resolves (n eps max|ev|). S M S with S = diag(1 /
  // sqrt(max_j |m_ij|)) has the same inertia (Sylvester) and far less spread.
  const Eigen::MatrixXd M = t.dense();
  const Eigen::VectorXd S = M.cwiseAbs().rowwise().maxCoeff().cwiseMax(1e-300).cwiseSqrt().cwiseInverse();
  const Oracle o = eigen_inertia(S.asDiagonal() * M * S.asDiagonal());
  g_sent.min_gap = std::min(g_sent.min_gap, o.min_abs / o.max_abs);
  if (o.zero > 0) {
    ++g_sent.ambiguous;
    return;
  }
  ++g_sent.checked;
  g_sent.wrong += INFO[14] != o.negative;
}
}  // namespace

TEST_CASE("On the first 60 KKT matrices Ipopt sends in a closed loop (15 under the sanitizers) INFO(15) is the dense negative count") {
  const bool many = GENERATE(false, true);  // 3 obstacles at N = 20, or 20 at N = 10
  kkt::register_with_ipopt();
  g_sent = Sent{};
  LSL_setMA27(&kkt::ma27ad, &checking_ma27bd, &kkt::ma27cd, &kkt::ma27id);
  const Trace n = many ? closed_loop(LinearSolver::Nmpc, 3.8, 8, many_obstacles(true), 10)
                       : closed_loop(LinearSolver::Nmpc, 3.8, 8);
  LSL_setMA27(&kkt::ma27ad, &kkt::ma27bd, &kkt::ma27cd, &kkt::ma27id);
  INFO("n " << g_sent.n << ", NZ " << g_sent.nz << " (" << g_sent.lower << " below, " << g_sent.upper
            << " above, " << g_sent.diagonal << " on the diagonal, " << g_sent.duplicates << " duplicates, "
            << g_sent.zero_diagonal_rows << " rows without a diagonal entry)");
  CHECK(g_sent.checked >= kDenseChecks * 5 / 6);
  CHECK(g_sent.wrong == 0);
  CHECK(g_sent.ambiguous == 0);
  WARN("Ipopt's KKT: n " << g_sent.n << ", NZ " << g_sent.nz << " (" << g_sent.lower << " below, " << g_sent.upper
                         << " above, " << g_sent.diagonal << " diagonal, " << g_sent.duplicates << " duplicates, "
                         << g_sent.zero_diagonal_rows << " rows without a diagonal entry); " << g_sent.factorizations
                         << " factorizations, " << g_sent.checked << " checked against eigenvalues, "
                         << g_sent.wrong << " wrong, " << g_sent.singular << " reported singular, min |ev|/max |ev| (scaled) "
                         << g_sent.min_gap);
}

TEST_CASE("Two controllers with nmpc's LDL' solve in parallel threads exactly as alone") {
  const Trace seq_a = closed_loop(LinearSolver::Nmpc, 3.8, 25);
  const Trace seq_b = closed_loop(LinearSolver::Nmpc, 2.5, 25);
  Trace par_a, par_b;
  std::thread ta([&] { par_a = closed_loop(LinearSolver::Nmpc, 3.8, 25); });
  std::thread tb([&] { par_b = closed_loop(LinearSolver::Nmpc, 2.5, 25); });
  ta.join();
  tb.join();
  CHECK(par_a.v == seq_a.v);  // bit for bit: no shared state
  CHECK(par_a.omega == seq_a.omega);
  CHECK(par_a.iterations == seq_a.iterations);
  CHECK(par_b.v == seq_b.v);
  CHECK(par_b.omega == seq_b.omega);
  CHECK(par_b.iterations == seq_b.iterations);
}
