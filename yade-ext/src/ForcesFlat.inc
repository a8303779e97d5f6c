// The flat (SIMD) path of the paper's (history-free) law, included once per ISA by
// Kernels.cpp with DRUMDEM_KERNEL_TARGET (a GCC target attribute, or nothing) and
// DRUMDEM_KERNEL_NAME (the function's name) defined. The OpenMP regions are outlined from
// the attributed function itself, so they are compiled for its ISA too.
//
// Pass A evaluates every slot of the half list as one flat, branch-free loop (gathers of
// both grains, contact and sliding decided by masks), storing the force on the row grain and
// n × F_t per slot; pass B gives each grain gravity, its walls, its own slots (+) and its
// incoming slots (−), in a fixed order. Pass A touches ~1.8 slots per contact but runs eight
// lanes at a time.
template <bool Periodic>
DRUMDEM_KERNEL_TARGET void DRUMDEM_KERNEL_NAME(FlatArgs& a) {
    const std::size_t n = a.n;
    const std::size_t nslot = a.nslot;
    const bool clip = a.clip;
    const double L = a.L, halfL = a.halfL;
    const double gx = a.gx, gy = a.gy, gz = a.gz;
    double KN[3], GN[3], GT[3], MU[3];
    for (int k = 0; k < 3; ++k) {
        KN[k] = a.KN[k]; GN[k] = a.GN[k]; GT[k] = a.GT[k]; MU[k] = a.MU[k];
    }
    const SimParams& p = *a.params;
    const walls::WallList& wallList = *a.walls;
    const ContactParams (*wallP)[2] = a.wallP;
    const PosRad* __restrict P = a.P;
    const Motion* __restrict M = a.M;
    const std::int32_t* __restrict ROW = a.ROW;
    const std::int32_t* __restrict NBR = a.NBR;
    const std::int32_t* __restrict START = a.START;
    const std::int32_t* __restrict INSTART = a.INSTART;
    const std::int32_t* __restrict INSLOT = a.INSLOT;
    const double* __restrict MASS = a.MASS;
    PairResult* __restrict PR = a.PR;
    double* __restrict FX = a.FX;
    double* __restrict FY = a.FY;
    double* __restrict FZ = a.FZ;
    double* __restrict TX = a.TX;
    double* __restrict TY = a.TY;
    double* __restrict TZ = a.TZ;
    double worst = 0.0, worstPairs = 0.0;
#pragma omp parallel num_threads(a.threads) reduction(max : worst)
    {
#pragma omp for simd schedule(static) reduction(max : worstPairs)
    for (std::size_t s = 0; s < nslot; ++s) {
        const std::int32_t i = ROW[s], j = NBR[s];
        double dz = P[j].z - P[i].z;
        if constexpr (Periodic) dz = wrapPeriodic(dz, L, halfL);
        const double dx = P[j].x - P[i].x, dy = P[j].y - P[i].y;
        const double ri = P[i].r, rj = P[j].r, rs = ri + rj;
        const double d2 = dx * dx + dy * dy + dz * dz;
        const bool touch = d2 < rs * rs;
        const double dist = std::sqrt(d2);
        const double inv = 1.0 / dist;
        const double nx = dx * inv, ny = dy * inv, nz = dz * inv;
        const double delta = rs - dist;
        // vrel = (v_i − v_j) + (r_i ω_i + r_j ω_j) × n
        const double ox = ri * M[i].wx + rj * M[j].wx, oy = ri * M[i].wy + rj * M[j].wy,
                     oz = ri * M[i].wz + rj * M[j].wz;
        const double ux = (M[i].vx - M[j].vx) + (oy * nz - oz * ny);
        const double uy = (M[i].vy - M[j].vy) + (oz * nx - ox * nz);
        const double uz = (M[i].vz - M[j].vz) + (ox * ny - oy * nx);
        const double vn = ux * nx + uy * ny + uz * nz;
        const int pk = int(M[i].kind) + int(M[j].kind);
        double fn = KN[pk] * delta + GN[pk] * vn;                    // normalForce
        fn = (clip && fn < 0.0) ? 0.0 : fn;
        const double tx = ux - vn * nx, ty = uy - vn * ny, tz = uz - vn * nz;
        const double vt2 = tx * tx + ty * ty + tz * tz;
        const double cap = MU[pk] * (fn > 0.0 ? fn : 0.0);          // regularizedCoulomb
        const bool sliding = GT[pk] * GT[pk] * vt2 > cap * cap;
        const double scale = sliding ? cap / std::sqrt(vt2) : GT[pk];
        const double fx = -fn * nx - scale * tx, fy = -fn * ny - scale * ty, fz = -fn * nz - scale * tz;
        const double ftx = -scale * tx, fty = -scale * ty, ftz = -scale * tz;
        PR[s].fx = touch ? fx : 0.0;
        PR[s].fy = touch ? fy : 0.0;
        PR[s].fz = touch ? fz : 0.0;
        PR[s].cx = touch ? ny * ftz - nz * fty : 0.0;
        PR[s].cy = touch ? nz * ftx - nx * ftz : 0.0;
        PR[s].cz = touch ? nx * fty - ny * ftx : 0.0;
        worstPairs = std::max(worstPairs, touch ? delta : 0.0);
    }
#pragma omp for schedule(static)
    for (std::size_t i = 0; i < n; ++i) {
        const Vec3 pi(P[i].x, P[i].y, P[i].z);
        const Vec3 vi(M[i].vx, M[i].vy, M[i].vz);
        const Vec3 wi(M[i].wx, M[i].wy, M[i].wz);
        const double ri = P[i].r, mi = MASS[i];
        Vec3 f(mi * gx, mi * gy, mi * gz);
        Vec3 t = Vec3::Zero();
        double deepest = 0.0;
        walls::wallForces<false>(p, wallList, wallP, int(M[i].kind), pi, vi, wi, ri, nullptr, f, t, deepest);
        Vec3 c = Vec3::Zero();
        for (std::int32_t s = START[i]; s < START[i + 1]; ++s) {
            f += Vec3(PR[s].fx, PR[s].fy, PR[s].fz);
            c += Vec3(PR[s].cx, PR[s].cy, PR[s].cz);
        }
        for (std::int32_t q = INSTART[i]; q < INSTART[i + 1]; ++q) {
            const PairResult& r = PR[INSLOT[q]];
            f -= Vec3(r.fx, r.fy, r.fz);
            c += Vec3(r.cx, r.cy, r.cz);
        }
        t += ri * c;
        FX[i] = f.x(); FY[i] = f.y(); FZ[i] = f.z();
        TX[i] = t.x(); TY[i] = t.y(); TZ[i] = t.z();
        worst = std::max(worst, deepest);
    }
    }
    a.worstWalls = worst;
    a.worstPairs = worstPairs;
}
