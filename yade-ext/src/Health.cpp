// The run guard's read-only state check (Simulation.h `Health`): it reads the arrays and
// the largest overlap the force passes record, and changes nothing.
#include <cmath>

#include "drumdem/Simulation.h"
#include "drumdem/Walls.h"

namespace drumdem {

Health Simulation::health() const {
    Health h;
    h.maxOverlapSeen = maxOverlapSeen_;
    const std::size_t n = size();
    const walls::WallList wl = walls::wallsOf(p_);
    auto fin = [](const std::vector<double>& a, std::size_t i) { return i >= a.size() || std::isfinite(a[i]); };
    for (std::size_t i = 0; i < n; ++i) {
        const bool ok = fin(x_, i) && fin(y_, i) && fin(z_, i) && fin(vx_, i) && fin(vy_, i) && fin(vz_, i) &&
                        fin(wx_, i) && fin(wy_, i) && fin(wz_, i) && fin(fx_, i) && fin(fy_, i) && fin(fz_, i) &&
                        fin(tx_, i) && fin(ty_, i) && fin(tz_, i);
        if (!ok) {
            if (h.nonFinite++ == 0) h.firstNonFinite = id_[i];
            continue;
        }
        if (walls::outsideAny(wl, Vec3(x_[i], y_[i], z_[i]))) {
            if (h.outside++ == 0) h.firstOutside = id_[i];
        }
    }
    if (!std::isfinite(maxOverlapSeen_) && h.nonFinite == 0) h.nonFinite = 1;  // never seen, but say so
    return h;
}

}  // namespace drumdem
