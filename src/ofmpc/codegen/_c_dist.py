"""C99 text for measured disturbances ``v`` (``ofmpc.disturbance``), templates.

Emitted only for a model with measured disturbances (``NDV = nd > 0``): the update of the
history's ``v`` slots (:func:`ofmpc.disturbance.measure`) and the public entries that take
``v_k`` and a preview ``v_{k+1}, ...`` (``MPC.step(..., v=, v_preview=)`` and
``MPC.hold(..., v=)``).  The slots, from ``VO`` on: ``v_k .. v_{k-n}``, with a noise
filter ``T`` their filtered values ``v^f_{k-1} .. v^f_{k-p}``, then the preview
``v_{k+j} - v_k``, ``j = 1 .. N-1``.
"""

#: ``measure_v`` and ``v_ok`` (as ``MEASURE_V``, ``V_OK``: ``step`` and ``hold`` call them),
#: placed after ``push_input``; emitted for every controller (no-ops for ``NDV = 0``).
MEASURE = r"""
#if !NDV  /* no measured disturbances: v, vp are NULL, nvp 0 */
#define V_OK(v, vp, nvp, lim) ((void)(v), (void)(vp), (void)(lim), (nvp) == 0)
#define MEASURE_V(h, out, v, vp, nvp, primed) ((void)0)
#else
#define V_OK(v, vp, nvp, lim) v_ok(v, vp, nvp, lim)
#define MEASURE_V(h, out, v, vp, nvp, primed) measure_v(h, out, v, vp, nvp, primed)
/* ofmpc.disturbance.measure: v_k (NULL: the last one held) shifted into the v slots (a
   bumpless start unprimed), its filtered value with T; the preview slots v_{k+j} - v_k
   (j = 1 .. N-1) from the first min(j, nvp) rows of vp (a short preview holds its last
   row; none: zeros) */
static void measure_v(const real *h, real *out, const real *v, const real *vp, int nvp,
                      int primed)
{
    real vk[NDV];
    const int vf = VO + (NMOD + 1) * NDV, pv = vf + PF * NDV;
    for (int c = 0; c < NDV; c++) vk[c] = v ? v[c] : h[VO + c];
#if MT
    if (primed) {  /* v^f_{k-1} = v_{k-1} - sum_i t_i v^f_{k-1-i} */
        real fresh[NDV];
        for (int c = 0; c < NDV; c++) {
            real acc = 0;
            for (int i = 0; i < MT; i++) acc += TF[i] * h[vf + i * NDV + c];
            fresh[c] = h[VO + c] - acc;
        }
        for (int i = vf + PF * NDV - 1; i >= vf + NDV; i--) out[i] = h[i - NDV];
        for (int c = 0; c < NDV; c++) out[vf + c] = fresh[c];
    } else {
        for (int j = 0; j < PF; j++)
            for (int c = 0; c < NDV; c++) out[vf + j * NDV + c] = vk[c] / (real)TSUM;
    }
#endif
    for (int j = NMOD; j >= 1; j--)
        for (int c = 0; c < NDV; c++)
            out[VO + j * NDV + c] = primed ? h[VO + (j - 1) * NDV + c] : vk[c];
    for (int c = 0; c < NDV; c++) out[VO + c] = vk[c];
    for (int j = 1; j < NP; j++) {
        int row = (j < nvp ? j : nvp) - 1;
        for (int c = 0; c < NDV; c++)
            out[pv + (j - 1) * NDV + c] = row < 0 ? 0 : vp[row * NDV + c] - vk[c];
    }
}

/* v (NDV) and the first min(nvp, N-1) preview rows (those the plan reads) finite and at
   most lim in magnitude (the step: DATA_RANGE, as y and w; the hold: MAX_ABS) */
static int v_ok(const real *v, const real *vp, int nvp, real lim)
{
    return nvp >= 0 && (!v || bounded(v, NDV, lim))
           && (!vp || bounded(vp, (nvp < NP - 1 ? nvp : NP - 1) * NDV, lim))
           && (vp || nvp == 0);
}
#endif
"""

#: The public entries (after ``step`` and ``hold``).
API = r"""
int @P@_step_measured(@P@_state *s, const real *y, const real *w, const real *wp,
                      const real *v, const real *vp, int nvp, const real *u_applied, real *u)
{
    return (!w) == (!wp) ? @PU@_REJECTED : step(s, y, w, wp, v, vp, nvp, u_applied, u);
}

int @P@_hold_measured(@P@_state *s, const real *y, const real *v, real *u)
{
    return hold(s, y, v, u);
}
"""

#: The header's declarations of :data:`API`.
HEADER_API = r"""/* Measured disturbances (@PU@_NDV values each): v is v_k (NULL: the last one
   held); vp holds nvp rows v_{k+1}, v_{k+2}, ... (NULL with nvp = 0: no preview; rows beyond
   N-1 are not read, a short preview holds its last row; v and the rows read beyond the
   data range: REJECTED, as y and w). One of w (NY) and wp (NWY) is given, the other NULL
   (as @P@_step_applied and @P@_step_preview). */
#define @PU@_NDV @NDV@
int @P@_step_measured(@P@_state *s, const @P@_real *y, const @P@_real *w,
                      const @P@_real *wp, const @P@_real *v, const @P@_real *vp, int nvp,
                      const @P@_real *u_applied, @P@_real *u);
/* As @P@_hold, with v_k (NULL: held) entering the history as in a step. */
int @P@_hold_measured(@P@_state *s, const @P@_real *y, const @P@_real *v, @P@_real *u);
"""
