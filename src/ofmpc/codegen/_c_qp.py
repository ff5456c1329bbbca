r"""C99 text of the generated QP: a dense dual active-set method (Goldfarb-Idnani).

The condensed QP ``min 1/2 z'Hz + g'z`` with every finite bound written as one
inequality ``n_i' z >= b_i`` (box bounds, then the rows of ``C``, lower bounds with
``n_i = C_j``, upper ones with ``n_i = -C_j``).  D. Goldfarb and A. Idnani, "A numerically
stable dual method for solving strictly convex quadratic programs", Math. Programming 27
(1983); the factor updates follow the QuadProg++ formulation: ``J = L^{-T} Q`` (``H = L L'``
factored at export, ``J0 = L^{-T}`` a constant) and the upper-triangular ``R`` of the
active normals, both updated by Givens reflections when a constraint enters or leaves.

Warm start: the previous step's working set, with its factors ``J`` and ``R`` as that
solve left them (they depend on ``H`` and the active normals only, not on the step's
vectors; rebuilt from ``J0`` when the last solve failed), the equality-constrained
optimum on it computed, and constraints with negative multipliers dropped; the dual
method continues from that pair.  Every change of the active set counts
as one iteration, capped by ``MAXIT``; the plan is then polished (a Newton step on the
final active set, kept when it verifies) and verified (primal feasibility, multiplier
signs, each row with a multiplier on its bound, stationarity, to ``KKT_TOL``) as
``ofmpc.refine`` verifies a solver's.
"""

QP = r"""
#define JA(i, j) s->J[(i) * NZ + (j)]
#define RA(i, j) s->R[(i) * NZ + (j)]

static inline real bscale(real b) { return rmax((real)1, RABS(b)); }

/* a'b with four partial sums, for the check and the polish: not latency-bound as dot()
   (whose order the rest of the step keeps) */
static inline real dot4(const real *a, const real *b, int n)
{
    real s0 = 0, s1 = 0, s2 = 0, s3 = 0;
    int i = 0;
    for (; i + 3 < n; i += 4) {
        s0 += a[i] * b[i];
        s1 += a[i + 1] * b[i + 1];
        s2 += a[i + 2] * b[i + 2];
        s3 += a[i + 3] * b[i + 3];
    }
    for (; i < n; i++) s0 += a[i] * b[i];
    return (s0 + s1) + (s2 + s3);
}

static inline real hyp(real a, real b)
{
    real x = RABS(a), y = RABS(b);
    real big = rmax(x, y), small = rmin(x, y);
    if (big == 0) return 0;
    small /= big;
    return big * RSQRT(1 + small * small);
}

/* Problem.step_vectors and Problem.recovering: g, the row bounds, each b_i */
static void qp_vectors(@P@_state *s, const real *wp, const real *up, const real *lo,
                       const real *hi, int out)
{
    const real *hn = s->d + NY;
    for (int i = 0; i < NV; i++)
        s->g[i] = wp ? dot(KGW + i * NWY, wp, NWY) + dot(KGH + i * HS, hn, HS)
                     : dot(KG + i * ND, s->d, ND);
    for (int i = NV; i < NZ; i++) s->g[i] = (real)G_SLACK;
    for (int j = 0; j < MH; j++) {
        real sh = dot(ROW_O + j * NU, up, NU);
        s->lrow[j] = CL0[j] - sh;
        s->urow[j] = CU0[j] - sh;
    }
    for (int j = MH; j < MC; j++) {
        real fy = dot(MSOFT + (j - MH) * HS, hn, HS);
        s->lrow[j] = CL0[j] - fy;
        s->urow[j] = CU0[j] - fy;
    }
    if (out) {
        for (int j = 0; j < MH; j++) {
            int c = ROW_CH[j];
            if (!(lo[c] > hi[c])) continue;
            real move = lo[c] > 0 ? hi[c] : lo[c];
            if (move < 0) s->urow[j] = rmax(s->urow[j], move);
            else s->lrow[j] = rmin(s->lrow[j], move);
        }
    }
    for (int i = 0; i < MI; i++) {
        int j = CI_ROW[i];
        s->b[i] = j < 0 ? CI_B0[i] : (CI_SIGN[i] > 0 ? s->lrow[j] : -s->urow[j]);
    }
}

static inline real slack(const real *x, int i, real b)
{
    real acc = 0;
    for (int p = CI_PTR[i]; p < CI_PTR[i + 1]; p++) acc += CI_VAL[p] * x[CI_IDX[p]];
    return acc - b;
}

/* dd = J' n_ip (n_ip sparse); returns |dd[iq:]|^2 in *tail and |dd|^2 in *all */
static void jtn(@P@_state *s, int ip, int iq, real *tail, real *all)
{
    real t = 0, a = 0;
    for (int j = 0; j < NZ; j++) s->dd[j] = 0;
    for (int p = CI_PTR[ip]; p < CI_PTR[ip + 1]; p++) {
        const real *row = &JA(CI_IDX[p], 0);
        real val = CI_VAL[p];
        for (int j = 0; j < NZ; j++) s->dd[j] += val * row[j];
    }
    for (int j = 0; j < NZ; j++) {
        a += s->dd[j] * s->dd[j];
        if (j >= iq) t += s->dd[j] * s->dd[j];
    }
    *tail = t;
    *all = a;
}

/* the constraint of dd enters: dd[iq:] reflected into dd[iq], J updated, R grows */
static int add_constraint(@P@_state *s, int iq)
{
    real *d = s->dd;
    for (int j = NZ - 1; j > iq && j > 0; j--) {
        real cc = d[j - 1], ss = d[j], h = hyp(cc, ss);
        if (h == 0) continue;
        d[j] = 0;
        ss /= h;
        cc /= h;
        if (cc < 0) { cc = -cc; ss = -ss; d[j - 1] = -h; } else { d[j - 1] = h; }
        real xny = ss / (1 + cc);
        for (int k = 0; k < NZ; k++) {
            real t1 = JA(k, j - 1), t2 = JA(k, j);
            JA(k, j - 1) = t1 * cc + t2 * ss;
            JA(k, j) = xny * (t1 + JA(k, j - 1)) - t2;
        }
    }
    for (int i = 0; i <= iq; i++) RA(i, iq) = d[i];
    return iq + 1;
}

/* the active constraint at position l leaves (the pending one at iq moves down) */
static int delete_constraint(@P@_state *s, int l, int iq)
{
    for (int i = l; i < iq - 1; i++) {
        s->A[i] = s->A[i + 1];
        s->u[i] = s->u[i + 1];
        for (int j = 0; j < NZ; j++) RA(j, i) = RA(j, i + 1);
    }
    s->A[iq - 1] = s->A[iq];
    s->u[iq - 1] = s->u[iq];
    s->A[iq] = -1;
    s->u[iq] = 0;
    for (int j = 0; j < iq; j++) RA(j, iq - 1) = 0;
    iq--;
    for (int j = l; j < iq; j++) {
        real cc = RA(j, j), ss = RA(j + 1, j), h = hyp(cc, ss);
        if (h == 0) continue;
        cc /= h;
        ss /= h;
        RA(j + 1, j) = 0;
        if (cc < 0) { RA(j, j) = -h; cc = -cc; ss = -ss; } else { RA(j, j) = h; }
        real xny = ss / (1 + cc);
        for (int k = j + 1; k < iq; k++) {
            real t1 = RA(j, k), t2 = RA(j + 1, k);
            RA(j, k) = t1 * cc + t2 * ss;
            RA(j + 1, k) = xny * (t1 + RA(j, k)) - t2;
        }
        for (int k = 0; k < NZ; k++) {
            real t1 = JA(k, j), t2 = JA(k, j + 1);
            JA(k, j) = t1 * cc + t2 * ss;
            JA(k, j + 1) = xny * (JA(k, j) + t1) - t2;
        }
    }
    return iq;
}

/* the equality-constrained optimum on the active set, negative multipliers dropped:
   R' t = b_A, R u = t + J1' g, x = J1 t - J2 J2' g */
static int settle(@P@_state *s, int iq)
{
    real *t = s->r, *u = s->u, *e = s->zd;
    if (iq > NZ) iq = NZ;  /* never: a bound the compiler can see */
    for (int pass = 0; pass <= NZ; pass++) {
        int worst = -1;
        for (int i = 0; i < iq; i++) {
            real acc = s->b[s->A[i]];
            for (int k = 0; k < i; k++) acc -= RA(k, i) * t[k];
            t[i] = acc / RA(i, i);
        }
        for (int i = iq - 1; i >= 0; i--) {
            real acc = t[i];
            for (int k = 0; k < NZ; k++) acc += JA(k, i) * s->g[k];
            for (int j = i + 1; j < iq; j++) acc -= RA(i, j) * u[j];
            u[i] = acc / RA(i, i);
            if (u[i] < 0 && (worst < 0 || u[i] < u[worst])) worst = i;
        }
        if (worst < 0) break;
        s->act[s->A[worst]] = 0;
        s->A[iq] = -1;
        u[iq] = 0;
        iq = delete_constraint(s, worst, iq);
    }
    for (int j = 0; j < NZ; j++) {
        real acc = 0;
        if (j >= iq)
            for (int k = 0; k < NZ; k++) acc -= JA(k, j) * s->g[k];
        e[j] = j < iq ? t[j] : acc;
    }
    for (int k = 0; k < NZ; k++) s->v[k] = dot(&JA(k, 0), e, NZ);
    return iq;
}

/* the start of the dual method: the last working set, its factors kept from the last
   solve when they are its own (else rebuilt from J0, independent normals only) */
static int warm_start(@P@_state *s, int nws)
{
    int iq = 0;
    if (nws > 0 && s->factored) {
        for (int k = 0; k < nws; k++) {
            s->A[k] = s->ws[k];
            s->act[s->ws[k]] = 1;
        }
        return settle(s, nws);
    }
    memcpy(s->J, J0, sizeof J0);
    for (int w = 0; w < nws; w++) {
        real tail, all;
        int ip = s->ws[w];
        jtn(s, ip, iq, &tail, &all);
        if (!(tail > (real)DEP_TOL * all)) continue;
        iq = add_constraint(s, iq);
        s->A[iq - 1] = ip;
        s->act[ip] = 1;
    }
    return settle(s, iq);
}

/* the library's check of a plan (ofmpc.refine): feasible, signs, each row with a
   multiplier on its bound, stationary */
static int verify(@P@_state *s, int iq)
{
    const real *x = s->v, *g = s->g;
    real gscale = 1, hz = 0, res = 0;
    for (int i = 0; i < NZ; i++) gscale = rmax(gscale, RABS(g[i]));
    for (int i = 0; i < MI; i++)
        if (!(slack(x, i, s->b[i]) >= -(real)KKT_TOL * bscale(s->b[i]))) return @PU@_INACCURATE;
    for (int k = 0; k < iq; k++) {  /* signs; complementarity: a multiplier, its bound */
        int c = s->A[k];
        if (!(s->u[k] >= -(real)KKT_TOL * gscale)) return @PU@_INACCURATE;
        if (s->u[k] > (real)KKT_TOL * gscale
            && !(slack(x, c, s->b[c]) <= (real)KKT_TOL * bscale(s->b[c])))
            return @PU@_INACCURATE;
    }
    real *ri = s->dd;
    for (int i = 0; i < NZ; i++) {
        real hzi = dot4(HQ + i * NZ, x, NZ);
        ri[i] = hzi + g[i];
        hz = rmax(hz, RABS(hzi));
    }
    for (int k = 0; k < iq; k++) {
        int c = s->A[k];
        for (int p = CI_PTR[c]; p < CI_PTR[c + 1]; p++) ri[CI_IDX[p]] -= s->u[k] * CI_VAL[p];
    }
    for (int i = 0; i < NZ; i++) res = RABS(ri[i]) > res || ri[i] != ri[i] ? RABS(ri[i]) : res;
    return res <= (real)KKT_TOL * rmax(gscale, hz) ? @PU@_OPTIMAL : @PU@_INACCURATE;
}

/* one Newton step on the final active set, from its factors J, R: the equality-constrained
   optimum x + J1 R^{-T} (b_A - N_A' x) - J2 J2' (H x + g), then R u = J1' (H x + g) (the
   dual method's x carries the rounding of every step it took; this one does not) */
static void polish(@P@_state *s, int iq)
{
    real *x = s->v, *gr = s->dd, *y = s->r, *e = s->zd;
    if (iq > NZ) iq = NZ;  /* never: a bound the compiler can see */
    for (int i = 0; i < NZ; i++) gr[i] = dot4(HQ + i * NZ, x, NZ) + s->g[i];
    for (int i = 0; i < iq; i++) {
        real acc = -slack(x, s->A[i], s->b[s->A[i]]);
        for (int k = 0; k < i; k++) acc -= RA(k, i) * y[k];
        y[i] = acc / RA(i, i);
    }
    for (int j = 0; j < NZ; j++) e[j] = j < iq ? y[j] : 0;
    for (int k = 0; k < NZ; k++)  /* e[iq:] = -J2' gr, row by row of J */
        for (int j = iq; j < NZ; j++) e[j] -= JA(k, j) * gr[k];
    for (int k = 0; k < NZ; k++) x[k] += dot4(&JA(k, 0), e, NZ);
    for (int i = 0; i < NZ; i++) gr[i] = dot4(HQ + i * NZ, x, NZ) + s->g[i];
    for (int i = 0; i < iq; i++) e[i] = 0;
    for (int k = 0; k < NZ; k++)  /* e[:iq] = J1' gr */
        for (int i = 0; i < iq; i++) e[i] += JA(k, i) * gr[k];
    for (int i = iq - 1; i >= 0; i--) {
        real acc = e[i];
        for (int j = i + 1; j < iq; j++) acc -= RA(i, j) * s->u[j];
        s->u[i] = acc / RA(i, i);
    }
}

/* the solution: polished if the polished pair verifies, else the dual method's own */
static int finish(@P@_state *s, int iq)
{
    memcpy(s->xs, s->v, sizeof s->xs);
    memcpy(s->us, s->u, sizeof s->us);
    polish(s, iq);
    if (verify(s, iq) == @PU@_OPTIMAL) return @PU@_OPTIMAL;
    memcpy(s->v, s->xs, sizeof s->xs);
    memcpy(s->u, s->us, sizeof s->us);
    return verify(s, iq);
}

/* one step of the dual method from the constraint ip: 1 entered, 0 a partial step,
   -1 infeasible */
static int dual_step(@P@_state *s, int ip, int *iq)
{
    real *x = s->v, *u = s->u, *r = s->r, *z = s->zd;
    real tail, all, t1 = 0;
    int n = *iq, l = -1;
    jtn(s, ip, n, &tail, &all);
    for (int k = 0; k < NZ; k++) {  /* primal direction z = J2 d2 */
        real acc = 0;
        for (int j = n; j < NZ; j++) acc += JA(k, j) * s->dd[j];
        z[k] = acc;
    }
    for (int i = n - 1; i >= 0; i--) {  /* dual direction R r = d1 */
        real acc = s->dd[i];
        for (int j = i + 1; j < n; j++) acc -= RA(i, j) * r[j];
        r[i] = acc / RA(i, i);
    }
    for (int k = 0; k < n; k++) {
        if (r[k] > 0 && (l < 0 || u[k] / r[k] < t1)) { t1 = u[k] / r[k]; l = k; }
    }
    int primal = tail > (real)DEP_TOL * all;
    if (!primal && l < 0) return -1;
    real t2 = primal ? -s->sv[ip] / tail : 0;
    int partial = !primal || (l >= 0 && t1 < t2);
    real t = partial ? t1 : t2;
    if (primal)
        for (int k = 0; k < NZ; k++) x[k] += t * z[k];
    for (int k = 0; k < n; k++) u[k] -= t * r[k];
    u[n] += t;
    if (!partial) {
        *iq = add_constraint(s, n);
        s->act[ip] = 1;
        return 1;
    }
    s->act[s->A[l]] = 0;
    *iq = delete_constraint(s, l, n);
    s->sv[ip] = slack(x, ip, s->b[ip]);
    return 0;
}

/* the QP of this step (qp_vectors first): plan in s->v, status returned */
static int qp_solve(@P@_state *s)
{
    int iq, it = 0, status = @PU@_ITERATION_LIMIT;
    memset(s->act, 0, sizeof s->act);
    iq = warm_start(s, WARM_START && s->ws_rung == R_ID ? s->nws : 0);
    for (int pass = 0; pass <= MAXIT; pass++) {
        int ip = -1;
        real worst = -(real)FEAS_TOL;
        for (int i = 0; i < MI; i++) {
            s->sv[i] = slack(s->v, i, s->b[i]);
            if (s->act[i]) continue;
            real q = s->sv[i] / bscale(s->b[i]);
            if (q < worst) { worst = q; ip = i; }
        }
        if (ip < 0) { status = finish(s, iq); break; }
        s->u[iq] = 0;
        s->A[iq] = ip;
        int entered = 0;
        while (!entered && it < MAXIT) {
            it++;
            entered = dual_step(s, ip, &iq);
            if (entered < 0) {
                s->iterations = it;
                s->nws = s->factored = 0;
                return @PU@_INFEASIBLE;
            }
        }
        if (!entered) {  /* the cap: the iterate is accepted only if it verifies */
            status = verify(s, iq) == @PU@_OPTIMAL ? @PU@_OPTIMAL : @PU@_ITERATION_LIMIT;
            break;
        }
    }
    s->iterations = it;
    s->nws = status == @PU@_OPTIMAL ? iq : 0;
    s->factored = status == @PU@_OPTIMAL;  /* J and R are those of ws */
    s->ws_rung = R_ID;
    for (int k = 0; k < s->nws; k++) s->ws[k] = s->A[k];
    return status;
}
"""
