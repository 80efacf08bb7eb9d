// Procedural cave interior: a watertight grid surface (floor, wall, dome) around a rounded
// rectangular plan, displaced by value noise and carved with niches, written as OBJ+MTL+JPEG.
//
// Layout of the surface. The floor and the dome are the same (Nx × Ny) grid over the rectangle
// [-a, a] × [-b, b], pushed radially onto a superellipse plan; the grid's boundary vertices are the
// P = 2(Nx + Ny) columns of the wall, whose rows 0 and Nz are shared with the floor and the dome
// rim. Vertex positions are pure functions of the grid indices, so they are computed while
// writing and only a per-sector texture-coordinate index map is kept in memory.
#include "tessera/builder/cave_generator.hpp"
#include "tessera/builder/image_codec.hpp"
#include "tessera/readers.hpp"

#include <nlohmann/json.hpp>

#include <algorithm>
#include <array>
#include <charconv>
#include <cmath>
#include <cstdio>
#include <exception>
#include <fstream>
#include <limits>
#include <stdexcept>
#include <string>
#include <thread>

namespace tessera {
namespace {

constexpr double kHalfX = 6.0;      // plan 12 m × 9 m
constexpr double kHalfY = 4.5;
constexpr double kPlanPower = 4.0;  // superellipse exponent: a rectangle with rounded corners
constexpr double kWallHeight = 8.0;
constexpr double kDomeRise = 3.0;
constexpr double kMargin = 0.02;    // atlas border around the charts
constexpr double kWallChartBottom = 0.6;  // image rows [0, 0.6) wall, [0.6, 1) floor | dome
constexpr std::uint32_t kNone = std::numeric_limits<std::uint32_t>::max();

// ---- deterministic value noise ----------------------------------------------------------------

std::uint32_t hash3(std::int32_t x, std::int32_t y, std::int32_t z, std::uint32_t seed) {
    std::uint32_t h = seed * 0x9E3779B9u;
    h ^= static_cast<std::uint32_t>(x) * 0x85EBCA6Bu;
    h = (h ^ (h >> 13)) * 0xC2B2AE35u;
    h ^= static_cast<std::uint32_t>(y) * 0x27D4EB2Fu;
    h = (h ^ (h >> 15)) * 0x165667B1u;
    h ^= static_cast<std::uint32_t>(z) * 0x9E3779B1u;
    h = (h ^ (h >> 16)) * 0x85EBCA77u;
    return h ^ (h >> 16);
}

double lattice(std::int32_t x, std::int32_t y, std::int32_t z, std::uint32_t seed) {
    return hash3(x, y, z, seed) * (2.0 / 4294967295.0) - 1.0;
}

double smooth(double t) { return t * t * (3.0 - 2.0 * t); }

// Trilinear value noise in [-1, 1].
double value_noise(double x, double y, double z, std::uint32_t seed) {
    const double fx = std::floor(x), fy = std::floor(y), fz = std::floor(z);
    const auto ix = static_cast<std::int32_t>(fx), iy = static_cast<std::int32_t>(fy),
               iz = static_cast<std::int32_t>(fz);
    const double tx = smooth(x - fx), ty = smooth(y - fy), tz = smooth(z - fz);
    double c[2][2];
    for (int dz = 0; dz < 2; ++dz)
        for (int dy = 0; dy < 2; ++dy) {
            const double v0 = lattice(ix, iy + dy, iz + dz, seed);
            const double v1 = lattice(ix + 1, iy + dy, iz + dz, seed);
            c[dz][dy] = v0 + (v1 - v0) * tx;
        }
    const double y0 = c[0][0] + (c[0][1] - c[0][0]) * ty;
    const double y1 = c[1][0] + (c[1][1] - c[1][0]) * ty;
    return y0 + (y1 - y0) * tz;
}

// Rock relief, metres: four octaves from 1 m to ~4 cm wavelength, about ±3 cm in all.
double relief(double x, double y, double z, std::uint32_t seed) {
    double sum = 0.0, amp = 0.018, freq = 1.0;
    for (int o = 0; o < 4; ++o, amp *= 0.5, freq *= 2.9)
        sum += amp * value_noise(x * freq, y * freq, z * freq, seed + 101u * o);
    return sum;
}

// ---- plan geometry ----------------------------------------------------------------------------

struct Vec3 {
    double x, y, z;
};

// Superellipse radius in the direction (ux, uy) (unit vector).
double plan_radius(double ux, double uy) {
    const double s = std::pow(std::abs(ux) / kHalfX, kPlanPower) +
                     std::pow(std::abs(uy) / kHalfY, kPlanPower);
    return std::pow(s, -1.0 / kPlanPower);
}

// Rectangle point → plan point on the same ray, scaled so the rectangle's boundary lands on the
// superellipse; t ∈ [0, 1] is the rectangle "radius" max(|x|/a, |y|/b).
struct PlanPoint {
    double x, y, t, ux, uy, radius;  // radius: superellipse radius along the ray
};

PlanPoint to_plan(double rx, double ry) {
    PlanPoint p{};
    const double len = std::hypot(rx, ry);
    p.t = std::max(std::abs(rx) / kHalfX, std::abs(ry) / kHalfY);
    if (len < 1e-12) {
        p.ux = 1.0, p.uy = 0.0, p.radius = kHalfX;
        return p;
    }
    p.ux = rx / len, p.uy = ry / len;
    p.radius = plan_radius(p.ux, p.uy);
    p.x = p.ux * p.radius * p.t;
    p.y = p.uy * p.radius * p.t;
    return p;
}

// Outward unit normal of the superellipse at a boundary point.
void outline_normal(double x, double y, double& nx, double& ny) {
    nx = std::pow(std::abs(x) / kHalfX, kPlanPower - 1.0) / kHalfX * (x < 0 ? -1.0 : 1.0);
    ny = std::pow(std::abs(y) / kHalfY, kPlanPower - 1.0) / kHalfY * (y < 0 ? -1.0 : 1.0);
    const double l = std::hypot(nx, ny);
    nx /= l, ny /= l;
}

struct Grid {
    int nx = 0, ny = 0, nz = 0;  // floor/dome cells nx × ny, wall rows nz
    int p = 0;                   // wall columns (periodic)
    double dx = 0, dy = 0;
    std::uint64_t triangles() const {
        return 4ull * std::uint64_t(nx) * ny + 2ull * std::uint64_t(p) * nz;
    }
    std::uint64_t wall_vertices() const { return std::uint64_t(p) * (nz + 1); }
    std::uint64_t interior_vertices() const { return std::uint64_t(nx - 1) * (ny - 1); }
    std::uint64_t vertices() const { return wall_vertices() + 2 * interior_vertices(); }
};

Grid size_grid(std::uint64_t target) {
    // Areas: floor + dome ≈ 4 a b each in cells, wall ≈ perimeter × height.
    const double cells = 2.0 * (2 * kHalfX) * (2 * kHalfY) + 2.0 * 2 * (2 * kHalfX + 2 * kHalfY) * kWallHeight;
    const double h = std::sqrt(cells / std::max<double>(double(target), 64.0));
    Grid g;
    g.nx = std::max(4, int(std::lround(2 * kHalfX / h)));
    g.ny = std::max(4, int(std::lround(2 * kHalfY / h)));
    g.p = 2 * (g.nx + g.ny);
    const double rest = double(target) - 4.0 * g.nx * g.ny;
    g.nz = std::max(2, int(std::lround(rest / (2.0 * g.p))));
    g.dx = 2 * kHalfX / g.nx;
    g.dy = 2 * kHalfY / g.ny;
    return g;
}

// Rectangle boundary point of wall column cc (continuous, counter-clockwise from (-a, -b)).
void column_rect(const Grid& g, double cc, double& rx, double& ry) {
    cc = std::fmod(cc, double(g.p));
    if (cc < 0) cc += g.p;
    if (cc <= g.nx) {
        rx = -kHalfX + cc * g.dx, ry = -kHalfY;
    } else if (cc <= g.nx + g.ny) {
        rx = kHalfX, ry = -kHalfY + (cc - g.nx) * g.dy;
    } else if (cc <= 2 * g.nx + g.ny) {
        rx = kHalfX - (cc - g.nx - g.ny) * g.dx, ry = kHalfY;
    } else {
        rx = -kHalfX, ry = kHalfY - (cc - 2 * g.nx - g.ny) * g.dy;
    }
}

// Continuous wall column of the ray through rectangle point (rx, ry) (inverse of column_rect).
double ray_column(const Grid& g, double rx, double ry) {
    const double t = std::max(std::abs(rx) / kHalfX, std::abs(ry) / kHalfY);
    if (t < 1e-12) return 0.0;
    const double bx = rx / t, by = ry / t;
    if (by <= -kHalfY + 1e-9 && bx < kHalfX) return (bx + kHalfX) / g.dx;
    if (bx >= kHalfX - 1e-9 && by < kHalfY) return g.nx + (by + kHalfY) / g.dy;
    if (by >= kHalfY - 1e-9 && bx > -kHalfX) return g.nx + g.ny + (kHalfX - bx) / g.dx;
    return 2 * g.nx + g.ny + (kHalfY - by) / g.dy;
}

int boundary_column(const Grid& g, int i, int j) {
    if (j == 0) return i;
    if (i == g.nx) return g.nx + j;
    if (j == g.ny) return g.nx + g.ny + (g.nx - i);
    return (2 * g.nx + g.ny + (g.ny - j)) % g.p;
}

// Dome meridian: plan radius fraction rho(s) for arc-length fraction s, so that the dome's rings
// are evenly spaced along the surface (a plan-uniform grid would stretch cells at the steep rim).
class DomeProfile {
public:
    DomeProfile() {
        const double r = 0.5 * (kHalfX + kHalfY);
        arc_[0] = 0.0;
        for (int k = 1; k < kN; ++k) {
            const double phi0 = 0.5 * M_PI * (k - 1) / (kN - 1), phi1 = 0.5 * M_PI * k / (kN - 1);
            arc_[k] = arc_[k - 1] + std::hypot(r * (std::sin(phi1) - std::sin(phi0)),
                                                kDomeRise * (std::cos(phi1) - std::cos(phi0)));
        }
        for (double& a : arc_) a /= arc_[kN - 1];
    }
    // s = 0 at the apex, 1 at the rim; returns rho = sin(phi).
    double rho(double s) const {
        const auto it = std::lower_bound(arc_.begin(), arc_.end(), s);
        const auto k = std::clamp<std::ptrdiff_t>(it - arc_.begin(), 1, kN - 1);
        const double f = (s - arc_[k - 1]) / std::max(1e-15, arc_[k] - arc_[k - 1]);
        const double phi = 0.5 * M_PI * (k - 1 + std::clamp(f, 0.0, 1.0)) / (kN - 1);
        return std::sin(phi);
    }

private:
    static constexpr int kN = 2048;
    std::array<double, kN> arc_{};
};

// ---- niches -----------------------------------------------------------------------------------

struct NicheCells {
    int c_lo, c_hi, r_lo, r_hi;  // mouth edges on grid lines; carved vertices strictly inside
    Niche niche;
};

double uniform(std::uint32_t seed, std::uint32_t k, double lo, double hi) {
    return lo + (hi - lo) * (hash3(int(k), 7, 13, seed) / 4294967295.0);
}

std::vector<NicheCells> place_niches(const Grid& g, std::uint32_t seed) {
    const int count = 4 + int(hash3(1, 2, 3, seed) % 5);  // 4..8
    std::vector<NicheCells> out;
    const int side_start[4] = {0, g.nx, g.nx + g.ny, 2 * g.nx + g.ny};
    const int side_cells[4] = {g.nx, g.ny, g.nx, g.ny};
    const double side_step[4] = {g.dx, g.dy, g.dx, g.dy};
    for (int side = 0; side < 4; ++side) {
        const int on_side = count / 4 + (side < count % 4 ? 1 : 0);
        // Niches sit on the flat middle half of each side, one slot each.
        const double len = side_cells[side] * side_step[side];
        const double mid_lo = 0.25 * len, slot = 0.5 * len / std::max(1, on_side);
        for (int s = 0; s < on_side; ++s) {
            const std::uint32_t k = std::uint32_t(side * 16 + s) * 8;
            const double width = uniform(seed, k, 0.5, 1.5);
            const double height = uniform(seed, k + 1, 0.8, 2.0);
            const double depth = uniform(seed, k + 2, 0.2, 0.5);
            const double centre = mid_lo + slot * (s + 0.5) +
                                  uniform(seed, k + 3, -0.5, 0.5) * std::max(0.0, slot - width - 0.2);
            const double zc = uniform(seed, k + 4, 1.5, 4.5);
            NicheCells n{};
            const double step = side_step[side];
            const int c0 = int(std::lround((centre - 0.5 * width) / step));
            const int c1 = std::max(c0 + 2, int(std::lround((centre + 0.5 * width) / step)));
            n.c_lo = side_start[side] + c0;
            n.c_hi = side_start[side] + c1;
            const double dz = kWallHeight / g.nz;
            n.r_lo = int(std::lround((zc - 0.5 * height) / dz));
            n.r_hi = std::max(n.r_lo + 2, int(std::lround((zc + 0.5 * height) / dz)));
            // Ground truth from the snapped grid lines: the mouth spans between them.
            double ax, ay, bx, by;
            column_rect(g, n.c_lo, ax, ay);
            column_rect(g, n.c_hi, bx, by);
            const PlanPoint pa = to_plan(ax, ay), pb = to_plan(bx, by);
            const double chord_x = pb.x - pa.x, chord_y = pb.y - pa.y;
            const double w = std::hypot(chord_x, chord_y);
            Niche& r = n.niche;
            r.center[0] = 0.5 * (pa.x + pb.x);
            r.center[1] = 0.5 * (pa.y + pb.y);
            r.center[2] = 0.5 * (n.r_lo + n.r_hi) * dz;
            // Columns run counter-clockwise, so the inward normal is the chord turned left.
            r.normal[0] = -chord_y / w;
            r.normal[1] = chord_x / w;
            r.normal[2] = 0.0;
            r.width = w;
            r.height = (n.r_hi - n.r_lo) * dz;
            r.depth = depth;
            out.push_back(n);
        }
    }
    return out;
}

// ---- surface ----------------------------------------------------------------------------------

class CaveSurface {
public:
    CaveSurface(const Grid& g, std::uint32_t seed) : g_(g), seed_(seed), niches_(place_niches(g, seed)) {}

    const Grid& grid() const { return g_; }
    const std::vector<NicheCells>& niches() const { return niches_; }

    Vec3 wall(int c, int r) const {
        double rx, ry;
        column_rect(g_, c, rx, ry);
        const PlanPoint p = to_plan(rx, ry);
        double nx, ny;
        outline_normal(p.x, p.y, nx, ny);
        const double z = kWallHeight * r / g_.nz;
        Vec3 v{p.x, p.y, z};
        for (const NicheCells& n : niches_) {
            if (c > n.c_lo && c < n.c_hi && r > n.r_lo && r < n.r_hi) {
                // Onto the niche's back plane, `depth` behind its mouth plane.
                const Niche& q = n.niche;
                const double off = (v.x - q.center[0]) * q.normal[0] + (v.y - q.center[1]) * q.normal[1];
                v.x -= (off + q.depth) * q.normal[0];
                v.y -= (off + q.depth) * q.normal[1];
                nx = -q.normal[0], ny = -q.normal[1];
                break;
            }
        }
        const double d = relief(p.x, p.y, z, seed_);
        return {v.x + nx * d, v.y + ny * d, v.z};
    }

    // Floor/dome grid vertex (i, j), strictly inside the grid.
    Vec3 floor(int i, int j) const {
        const PlanPoint p = to_plan(-kHalfX + i * g_.dx, -kHalfY + j * g_.dy);
        // The floor is flatter than the walls: a third of the relief.
        return {p.x, p.y, relief(p.x, p.y, 0.0, seed_ + 7u) / 3.0};
    }

    Vec3 dome(int i, int j) const {
        const PlanPoint p = dome_plan(i, j);
        const double rho = p.t;
        const double z = kWallHeight + kDomeRise * std::sqrt(std::max(0.0, 1.0 - rho * rho));
        // Ellipsoid normal, pointing out of the cave.
        double nx = p.x / (p.radius * p.radius), ny = p.y / (p.radius * p.radius),
               nz = (z - kWallHeight) / (kDomeRise * kDomeRise);
        const double l = std::sqrt(nx * nx + ny * ny + nz * nz);
        const double d = relief(p.x, p.y, z, seed_) / l;
        return {p.x + nx * d, p.y + ny * d, z + nz * d};
    }

    // Plan point of a dome vertex: ring spacing even in arc length (t of the result is rho).
    PlanPoint dome_plan(int i, int j) const {
        PlanPoint p = to_plan(-kHalfX + i * g_.dx, -kHalfY + j * g_.dy);
        const double rho = profile_.rho(p.t);
        p.x = p.ux * p.radius * rho;
        p.y = p.uy * p.radius * rho;
        p.t = rho;
        return p;
    }

private:
    Grid g_;
    std::uint32_t seed_;
    std::vector<NicheCells> niches_;
    DomeProfile profile_;
};

// ---- texture atlases --------------------------------------------------------------------------

struct Sector {
    int c0, c1;                       // wall columns [c0, c1]
    double px0, py0, scale;           // plan → chart: (x - px0) * scale, (y - py0) * scale
    double chart_w, chart_h;          // chart box size (image units)
};

std::vector<Sector> make_sectors(const Grid& g, int atlases) {
    std::vector<Sector> s(atlases);
    for (int k = 0; k < atlases; ++k) {
        s[k].c0 = int(std::lround(double(k) * g.p / atlases));
        s[k].c1 = int(std::lround(double(k + 1) * g.p / atlases));
        double mnx = 0, mny = 0, mxx = 0, mxy = 0;  // the wedge includes the centre
        for (int c = s[k].c0; c <= s[k].c1; ++c) {
            double rx, ry;
            column_rect(g, c, rx, ry);
            const PlanPoint p = to_plan(rx, ry);
            mnx = std::min(mnx, p.x), mny = std::min(mny, p.y);
            mxx = std::max(mxx, p.x), mxy = std::max(mxy, p.y);
        }
        // Cells straddling the wedge's rays reach one cell beyond it.
        const double pad = 1.5 * std::max(g.dx, g.dy);
        mnx -= pad, mny -= pad, mxx += pad, mxy += pad;
        s[k].chart_w = 0.5 - 2 * kMargin;
        s[k].chart_h = 1.0 - kWallChartBottom - 2 * kMargin;
        s[k].scale = std::min(s[k].chart_w / (mxx - mnx), s[k].chart_h / (mxy - mny));
        s[k].px0 = mnx, s[k].py0 = mny;
    }
    return s;
}

int sector_of_column(const std::vector<Sector>& s, double cc) {
    for (std::size_t k = 0; k < s.size(); ++k)
        if (cc < s[k].c1) return int(k);
    return int(s.size()) - 1;
}

// Image coordinates (x right, y down, [0,1]) of the charts.
void wall_uv(const Sector& s, int c, int r, int nz, double& x, double& y) {
    x = kMargin + (1 - 2 * kMargin) * double(c - s.c0) / double(s.c1 - s.c0);
    y = kWallChartBottom - kMargin - (kWallChartBottom - 2 * kMargin) * double(r) / nz;
}
void plan_uv(const Sector& s, double px, double py, bool dome, double& x, double& y) {
    x = (dome ? 0.5 : 0.0) + kMargin + (px - s.px0) * s.scale;
    y = 1.0 - kMargin - (py - s.py0) * s.scale;
}

void hsv_to_rgb(double h, double s, double v, double rgb[3]) {
    h = std::fmod(h, 1.0) * 6.0;
    const int i = int(h);
    const double f = h - i, p = v * (1 - s), q = v * (1 - s * f), t = v * (1 - s * (1 - f));
    const double tab[6][3] = {{v, t, p}, {q, v, p}, {p, v, t}, {p, q, v}, {t, p, v}, {v, p, q}};
    for (int c = 0; c < 3; ++c) rgb[c] = tab[i % 6][c];
}

// Distance (in the same unit as v) to the nearest whole metre.
double to_grid_line(double v) { return std::abs(v - std::round(v)); }

void write_atlas(const std::filesystem::path& file, const Grid& g, const Sector& s,
                 const std::vector<double>& arc, int k, int atlases, int size, std::uint32_t seed) {
    std::vector<unsigned char> pixels(std::size_t(size) * size * 3);
    const double hue = double(k) / atlases;
    const double wall_cols = s.c1 - s.c0;
    for (int py = 0; py < size; ++py) {
        const double y = (py + 0.5) / size;
        for (int px = 0; px < size; ++px) {
            const double x = (px + 0.5) / size;
            // Stone: per-atlas hue, noisy lightness.
            const double n = value_noise(x * 40, y * 40, 0.5, seed + 11u) * 0.5 +
                             value_noise(x * 160, y * 160, 1.5, seed + 12u) * 0.25 +
                             value_noise(x * 640, y * 640, 2.5, seed + 13u) * 0.125;
            double rgb[3];
            hsv_to_rgb(hue, 0.35, 0.62 + 0.22 * n, rgb);
            double line_width = 0, du = 0, dv = 0;  // metres to the nearest grid line
            if (y < kWallChartBottom) {
                const double cc = s.c0 + (x - kMargin) / (1 - 2 * kMargin) * wall_cols;
                const double z = (kWallChartBottom - kMargin - y) / (kWallChartBottom - 2 * kMargin) * kWallHeight;
                const int c = std::clamp(int(std::floor(cc)), 0, g.p - 1);
                const double a = arc[c] + (arc[c + 1] - arc[c]) * (cc - c);
                du = to_grid_line(a), dv = to_grid_line(z);
                line_width = 1.5 * kWallHeight / ((kWallChartBottom - 2 * kMargin) * size);
                // Painted bands and a row of haloed figures.
                if ((z > 2.0 && z < 2.25) || (z > 6.0 && z < 6.15)) {
                    const double band[3] = {0.55, 0.12, 0.08};
                    for (int ch = 0; ch < 3; ++ch) rgb[ch] = band[ch] * (0.85 + 0.15 * n);
                }
                const double fx = a - 2.0 * std::round(a / 2.0), fz = z - 4.0;
                const double r = std::hypot(fx, fz);
                if (r < 0.4) {
                    const double fig[3] = {0.80, 0.62, 0.18};
                    for (int ch = 0; ch < 3; ++ch) rgb[ch] = fig[ch] * (0.8 + 0.2 * n);
                    if (r > 0.34) rgb[0] = 0.15, rgb[1] = 0.25, rgb[2] = 0.6;
                }
            } else {
                const bool dome = x >= 0.5;
                const double wx = ((x - (dome ? 0.5 : 0.0)) - kMargin) / s.scale + s.px0;
                const double wy = (1.0 - kMargin - y) / s.scale + s.py0;
                du = to_grid_line(wx), dv = to_grid_line(wy);
                line_width = 1.5 / (s.scale * size);
                if (dome) {
                    const double rr = std::hypot(wx, wy);
                    if (std::abs(rr - 2.0) < 0.08 || std::abs(rr - 3.5) < 0.05) {
                        rgb[0] = 0.2, rgb[1] = 0.45, rgb[2] = 0.35;
                    }
                }
            }
            if (du < line_width || dv < line_width) rgb[0] = rgb[1] = rgb[2] = 0.08;
            unsigned char* out = &pixels[(std::size_t(py) * size + px) * 3];
            for (int ch = 0; ch < 3; ++ch)
                out[ch] = static_cast<unsigned char>(std::clamp(rgb[ch], 0.0, 1.0) * 255.0 + 0.5);
        }
    }
    write_image_file(file.string(), size, size, pixels.data(), "jpeg:90");
}

// ---- OBJ output -------------------------------------------------------------------------------

class ObjWriter {
public:
    explicit ObjWriter(const std::filesystem::path& file) : path_(file) {
        f_ = std::fopen(file.string().c_str(), "wb");
        if (!f_) throw std::runtime_error("generate_cave: cannot create " + file.string());
        buf_.resize(kBuf);
    }
    ~ObjWriter() {
        if (f_) std::fclose(f_);
    }
    void text(std::string_view s) {
        reserve(s.size());
        std::copy(s.begin(), s.end(), buf_.data() + n_);
        n_ += s.size();
    }
    void v(const Vec3& p) {
        reserve(64);
        put("v ", 2);
        num(p.x, 4), put(" ", 1), num(p.y, 4), put(" ", 1), num(p.z, 4), put("\n", 1);
    }
    void vt(double u, double v) {
        reserve(48);
        put("vt ", 3);
        num(u, 6), put(" ", 1), num(v, 6), put("\n", 1);
    }
    // Corners are (position, texcoord) pairs, 0-based.
    void f(std::uint64_t a, std::uint64_t ta, std::uint64_t b, std::uint64_t tb, std::uint64_t c,
           std::uint64_t tc) {
        reserve(96);
        put("f ", 2);
        corner(a, ta), put(" ", 1), corner(b, tb), put(" ", 1), corner(c, tc), put("\n", 1);
    }
    void close() {
        flush();
        if (std::fclose(f_) != 0) {
            f_ = nullptr;
            throw std::runtime_error("generate_cave: cannot write " + path_.string());
        }
        f_ = nullptr;
    }

private:
    static constexpr std::size_t kBuf = 8u << 20;
    void reserve(std::size_t k) {
        if (n_ + k > buf_.size()) flush();
    }
    void flush() {
        if (n_ && std::fwrite(buf_.data(), 1, n_, f_) != n_)
            throw std::runtime_error("generate_cave: cannot write " + path_.string());
        n_ = 0;
    }
    void put(const char* s, std::size_t k) {
        std::copy(s, s + k, buf_.data() + n_);
        n_ += k;
    }
    void num(double x, int precision) {
        if (std::abs(x) < 0.5 * std::pow(10.0, -precision)) x = 0.0;  // no "-0.0000"
        n_ = std::to_chars(buf_.data() + n_, buf_.data() + buf_.size(), x, std::chars_format::fixed,
                           precision).ptr - buf_.data();
    }
    void corner(std::uint64_t a, std::uint64_t t) {
        n_ = std::to_chars(buf_.data() + n_, buf_.data() + buf_.size(), a + 1).ptr - buf_.data();
        put("/", 1);
        n_ = std::to_chars(buf_.data() + n_, buf_.data() + buf_.size(), t + 1).ptr - buf_.data();
    }
    std::filesystem::path path_;
    std::FILE* f_ = nullptr;
    std::vector<char> buf_;
    std::size_t n_ = 0;
};

void write_text_file(const std::filesystem::path& file, const std::string& content);

// `from` (an atlas) with every sRGB value scaled by `gain`, losslessly (PNG), so that the gain is
// the only difference between the tiles' copies.
void write_scaled_copy(const std::filesystem::path& from, const std::filesystem::path& to, double gain) {
    DecodedImage image = read_rgb_file(from.string());
    for (auto& p : image.pixels) p = static_cast<unsigned char>(std::clamp(p * gain + 0.5, 0.0, 255.0));
    write_image_file(to.string(), image.width, image.height, image.pixels.data(), "zip:6");
}

// DIR/cave.obj cut into tiles (by triangle centroid), written as ContextCapture lays out a tiled
// production; see CaveOptions::context_capture_tiles and context_capture_rows.
void write_context_capture(const std::filesystem::path& dir, int columns, int rows, int atlases, double jitter, std::uint32_t seed) {
    const Mesh cave = read_obj(dir / "cave.obj");
    double lo[3] = {INFINITY, INFINITY, INFINITY}, hi[3] = {-INFINITY, -INFINITY, -INFINITY};
    for (std::size_t v = 0; v < cave.vertex_count(); ++v)
        for (int k = 0; k < 3; ++k) {
            lo[k] = std::min(lo[k], double(cave.positions[3 * v + std::size_t(k)]));
            hi[k] = std::max(hi[k], double(cave.positions[3 * v + std::size_t(k)]));
        }
    const int tiles = columns * std::max(rows, 1);
    std::vector<std::vector<std::uint32_t>> slab(static_cast<std::size_t>(tiles));
    for (std::uint32_t t = 0; t < cave.triangle_count(); ++t) {
        double c3[3] = {0, 0, 0};
        for (int c = 0; c < 3; ++c)
            for (int k = 0; k < 3; ++k)
                c3[k] += cave.positions[3 * std::size_t(cave.indices[3 * std::size_t(t) + std::size_t(c)]) + std::size_t(k)] / 3.0;
        int i = 0;
        if (rows <= 0) {
            double x = 0;
            for (int c = 0; c < 3; ++c) x += cave.positions[3 * std::size_t(cave.indices[3 * std::size_t(t) + std::size_t(c)])];
            i = std::clamp(int((x / 3 - lo[0]) / (hi[0] - lo[0]) * tiles), 0, tiles - 1);
        } else {
            const double mx = 0.5 * (lo[0] + hi[0]), my = 0.5 * (lo[1] + hi[1]);
            const double around = (std::atan2(c3[1] - my, c3[0] - mx) + M_PI) / (2 * M_PI);
            const int col = std::clamp(int(around * columns), 0, columns - 1);
            const int row = std::clamp(int((c3[2] - lo[2]) / (hi[2] - lo[2]) * rows), 0, rows - 1);
            i = row * columns + col;
        }
        slab[std::size_t(i)].push_back(t);
    }
    for (int i = 0; i < tiles; ++i) {
        char name[32];
        if (rows <= 0) std::snprintf(name, sizeof name, "Tile_+%03d_+000", i);
        else std::snprintf(name, sizeof name, "Tile_+%03d_+%03d", i % columns, i / columns);
        const std::filesystem::path folder = dir / "Data" / name;
        std::filesystem::create_directories(folder);
        std::string mtl;
        const double gain = 1 + jitter * (2.0 * (hash3(i, 0, 0, seed + 101) % 10001) / 10000.0 - 1);
        for (int k = 0; k < atlases; ++k) {
            const std::string atlas = "atlas_" + std::to_string(k), copy = std::string(name) + "_" + atlas + ".png";
            if (jitter > 0) write_scaled_copy(dir / (atlas + ".jpg"), folder / copy, gain);
            mtl += "newmtl " + atlas + "\nKd 1 1 1\nmap_Kd " + (jitter > 0 ? copy : "../../" + atlas + ".jpg") + "\n";
        }
        write_text_file(folder / (std::string(name) + ".mtl"), mtl);
        // The tile's own vertices (a seam vertex is in both tiles), in first-use order.
        std::vector<std::uint32_t> local(cave.vertex_count(), kNone), used;
        for (std::uint32_t t : slab[std::size_t(i)])
            for (int c = 0; c < 3; ++c) {
                const std::uint32_t v = cave.indices[3 * std::size_t(t) + std::size_t(c)];
                if (local[v] == kNone) {
                    local[v] = std::uint32_t(used.size());
                    used.push_back(v);
                }
            }
        std::string obj = "# Tessera procedural cave, ContextCapture-style tile " + std::string(name) + "\nmtllib " +
                          std::string(name) + ".mtl\n";
        char line[160];
        for (std::uint32_t v : used) {
            double p[3];
            for (int k = 0; k < 3; ++k) {
                p[k] = cave.origin[std::size_t(k)] + double(cave.positions[3 * std::size_t(v) + std::size_t(k)]);
                // Jitter of -3..3 × 0.01 mm, a function of the position (seam copies of one vertex
                // with different texture coordinates move together).
                if (i > 0) {
                    const auto q = [&](int a) { return std::int32_t(std::llround(cave.positions[3 * std::size_t(v) + std::size_t(a)] * 1e4)); };
                    p[k] += 1e-5 * (int(hash3(q(0), q(1), q(2), std::uint32_t(17 * i + k)) % 7) - 3);
                }
            }
            std::snprintf(line, sizeof line, "v %.5f %.5f %.5f\n", p[0], p[1], p[2]);
            obj += line;
        }
        for (std::uint32_t v : used) {
            std::snprintf(line, sizeof line, "vt %.6f %.6f\n", double(cave.uvs[2 * std::size_t(v)]), 1.0 - double(cave.uvs[2 * std::size_t(v) + 1]));
            obj += line;
        }
        for (int k = 0; k < atlases; ++k) {
            obj += "usemtl atlas_" + std::to_string(k) + "\n";
            for (std::uint32_t t : slab[std::size_t(i)]) {
                if (cave.triangle_material[t] != std::uint32_t(k)) continue;
                const std::uint32_t* f = &cave.indices[3 * std::size_t(t)];
                std::snprintf(line, sizeof line, "f %u/%u %u/%u %u/%u\n", local[f[0]] + 1, local[f[0]] + 1, local[f[1]] + 1,
                              local[f[1]] + 1, local[f[2]] + 1, local[f[2]] + 1);
                obj += line;
            }
        }
        write_text_file(folder / (std::string(name) + ".obj"), obj);
    }
    write_text_file(dir / "metadata.xml",
                    "<?xml version=\"1.0\" encoding=\"utf-8\"?>\n<ModelMetadata version=\"1\">\n"
                    "\t<SRS>ENU:40.1097,113.1250</SRS>\n\t<SRSOrigin>0,0,0</SRSOrigin>\n</ModelMetadata>\n");
}

void write_text_file(const std::filesystem::path& file, const std::string& content) {
    auto tmp = file;
    tmp += ".tmp";
    {
        std::ofstream out(tmp, std::ios::binary);
        out << content;
        if (!out) throw std::runtime_error("generate_cave: cannot write " + tmp.string());
    }
    std::filesystem::rename(tmp, file);
}

}  // namespace

CaveInfo generate_cave(const CaveOptions& options, const std::filesystem::path& dir) {
    if (options.triangles < 1000)
        throw std::invalid_argument("generate_cave: at least 1000 triangles are needed, got " +
                                    std::to_string(options.triangles));
    if (!(options.brightness_jitter >= 0 && options.brightness_jitter < 0.5))
        throw std::invalid_argument("generate_cave: brightness_jitter must be in [0, 0.5)");
    if (options.atlases < 1 || options.atlases > 64)
        throw std::invalid_argument("generate_cave: atlases must be in 1..64, got " +
                                    std::to_string(options.atlases));
    if (options.texture_size < 16 || options.texture_size > 16384)
        throw std::invalid_argument("generate_cave: texture_size must be in 16..16384, got " +
                                    std::to_string(options.texture_size));
    std::filesystem::create_directories(dir);

    const Grid g = size_grid(options.triangles);
    const CaveSurface surface(g, options.seed);
    const int K = options.atlases;
    const std::vector<Sector> sectors = make_sectors(g, K);

    // Cumulative arc length along the wall's base, per column (for the metre grid in textures).
    std::vector<double> arc(g.p + 1, 0.0);
    for (int c = 1; c <= g.p; ++c) {
        double ax, ay, bx, by;
        column_rect(g, c - 1, ax, ay);
        column_rect(g, c, bx, by);
        const PlanPoint pa = to_plan(ax, ay), pb = to_plan(bx, by);
        arc[c] = arc[c - 1] + std::hypot(pb.x - pa.x, pb.y - pa.y);
    }

    // Vertex numbering: wall (c, r) first, then floor interior, then dome interior.
    const std::uint64_t wall_count = g.wall_vertices();
    const auto wall_id = [&](int c, int r) { return std::uint64_t(c % g.p) * (g.nz + 1) + r; };
    const auto interior = [&](int i, int j) { return std::uint64_t(j - 1) * (g.nx - 1) + (i - 1); };
    const auto floor_id = [&](int i, int j) {
        if (i == 0 || j == 0 || i == g.nx || j == g.ny) return wall_id(boundary_column(g, i, j), 0);
        return wall_count + interior(i, j);
    };
    const auto dome_id = [&](int i, int j) {
        if (i == 0 || j == 0 || i == g.nx || j == g.ny) return wall_id(boundary_column(g, i, j), g.nz);
        return wall_count + g.interior_vertices() + interior(i, j);
    };
    // Sector of each floor/dome cell (by the wall column its centre's ray reaches): 1 byte a cell.
    std::vector<std::uint8_t> cell_sectors(std::size_t(g.nx) * g.ny);
    for (int j = 0; j < g.ny; ++j)
        for (int i = 0; i < g.nx; ++i)
            cell_sectors[std::size_t(j) * g.nx + i] = static_cast<std::uint8_t>(sector_of_column(
                sectors, ray_column(g, -kHalfX + (i + 0.5) * g.dx, -kHalfY + (j + 0.5) * g.dy)));
    const auto cell_sector = [&](int i, int j) { return int(cell_sectors[std::size_t(j) * g.nx + i]); };

    // The atlases depend only on the grid: paint them on a second thread while the OBJ streams out.
    std::exception_ptr atlas_error;
    std::thread atlas_writer([&] {
        try {
            for (int k = 0; k < K; ++k)
                write_atlas(dir / ("atlas_" + std::to_string(k) + ".jpg"), g, sectors[k], arc, k, K,
                            options.texture_size, options.seed);
        } catch (...) {
            atlas_error = std::current_exception();
        }
    });
    struct JoinGuard {
        std::thread& t;
        ~JoinGuard() {
            if (t.joinable()) t.join();
        }
    } join_guard{atlas_writer};

    ObjWriter obj(dir / "cave.obj.tmp");
    obj.text("# Tessera procedural cave, seed " + std::to_string(options.seed) + "\nmtllib cave.mtl\n");
    for (int c = 0; c < g.p; ++c)
        for (int r = 0; r <= g.nz; ++r) obj.v(surface.wall(c, r));
    for (int j = 1; j < g.ny; ++j)
        for (int i = 1; i < g.nx; ++i) obj.v(surface.floor(i, j));
    for (int j = 1; j < g.ny; ++j)
        for (int i = 1; i < g.nx; ++i) obj.v(surface.dome(i, j));

    // Texture coordinates, per sector: the wall strip, then the floor and dome vertices its cells
    // use (one local index map shared by floor and dome, which have the same cells).
    const std::size_t grid_vertices = std::size_t(g.nx + 1) * (g.ny + 1);
    std::vector<std::uint64_t> wall_vt(K), floor_vt(K), dome_vt(K);
    std::vector<std::vector<std::uint32_t>> local(K);
    std::uint64_t vt_count = 0;
    for (int k = 0; k < K; ++k) {
        const Sector& s = sectors[k];
        wall_vt[k] = vt_count;
        for (int c = s.c0; c <= s.c1; ++c)
            for (int r = 0; r <= g.nz; ++r) {
                double x, y;
                wall_uv(s, c, r, g.nz, x, y);
                obj.vt(x, 1.0 - y);
                ++vt_count;
            }
        local[k].assign(grid_vertices, kNone);
        std::uint32_t used = 0;
        for (int j = 0; j <= g.ny; ++j)
            for (int i = 0; i <= g.nx; ++i) {
                bool hit = false;
                for (int dj = -1; dj <= 0 && !hit; ++dj)
                    for (int di = -1; di <= 0 && !hit; ++di) {
                        const int ci = i + di, cj = j + dj;
                        if (ci >= 0 && cj >= 0 && ci < g.nx && cj < g.ny && cell_sector(ci, cj) == k) hit = true;
                    }
                if (hit) local[k][std::size_t(j) * (g.nx + 1) + i] = used++;
            }
        for (int pass = 0; pass < 2; ++pass) {
            (pass == 0 ? floor_vt : dome_vt)[k] = vt_count;
            for (int j = 0; j <= g.ny; ++j)
                for (int i = 0; i <= g.nx; ++i) {
                    if (local[k][std::size_t(j) * (g.nx + 1) + i] == kNone) continue;
                    const PlanPoint p = pass == 0 ? to_plan(-kHalfX + i * g.dx, -kHalfY + j * g.dy)
                                                  : surface.dome_plan(i, j);
                    double x, y;
                    plan_uv(s, p.x, p.y, pass == 1, x, y);
                    obj.vt(x, 1.0 - y);
                    ++vt_count;
                }
        }
    }

    // Faces, one material group per sector; windings face the cave's interior.
    std::uint64_t faces = 0;
    for (int k = 0; k < K; ++k) {
        const Sector& s = sectors[k];
        obj.text("usemtl atlas_" + std::to_string(k) + "\n");
        const auto wvt = [&](int c, int r) { return wall_vt[k] + std::uint64_t(c - s.c0) * (g.nz + 1) + r; };
        for (int c = s.c0; c < s.c1; ++c)
            for (int r = 0; r < g.nz; ++r) {
                const auto a = wall_id(c, r), b = wall_id(c + 1, r), cc = wall_id(c + 1, r + 1), d = wall_id(c, r + 1);
                obj.f(a, wvt(c, r), cc, wvt(c + 1, r + 1), b, wvt(c + 1, r));
                obj.f(a, wvt(c, r), d, wvt(c, r + 1), cc, wvt(c + 1, r + 1));
                faces += 2;
            }
        const auto lv = [&](int i, int j) { return std::uint64_t(local[k][std::size_t(j) * (g.nx + 1) + i]); };
        for (int j = 0; j < g.ny; ++j)
            for (int i = 0; i < g.nx; ++i) {
                if (cell_sector(i, j) != k) continue;
                // Floor: counter-clockwise seen from above (normal up).
                obj.f(floor_id(i, j), floor_vt[k] + lv(i, j), floor_id(i + 1, j), floor_vt[k] + lv(i + 1, j),
                      floor_id(i + 1, j + 1), floor_vt[k] + lv(i + 1, j + 1));
                obj.f(floor_id(i, j), floor_vt[k] + lv(i, j), floor_id(i + 1, j + 1),
                      floor_vt[k] + lv(i + 1, j + 1), floor_id(i, j + 1), floor_vt[k] + lv(i, j + 1));
                // Dome: clockwise seen from above (normal down).
                obj.f(dome_id(i, j), dome_vt[k] + lv(i, j), dome_id(i + 1, j + 1), dome_vt[k] + lv(i + 1, j + 1),
                      dome_id(i + 1, j), dome_vt[k] + lv(i + 1, j));
                obj.f(dome_id(i, j), dome_vt[k] + lv(i, j), dome_id(i, j + 1), dome_vt[k] + lv(i, j + 1),
                      dome_id(i + 1, j + 1), dome_vt[k] + lv(i + 1, j + 1));
                faces += 4;
            }
        std::vector<std::uint32_t>().swap(local[k]);
    }
    obj.close();

    std::string mtl = "# Tessera procedural cave\n";
    for (int k = 0; k < K; ++k)
        mtl += "newmtl atlas_" + std::to_string(k) + "\nKa 0 0 0\nKd 1 1 1\nKs 0 0 0\nd 1\nillum 1\nmap_Kd atlas_" +
               std::to_string(k) + ".jpg\n\n";
    atlas_writer.join();
    if (atlas_error) std::rethrow_exception(atlas_error);
    write_text_file(dir / "cave.mtl", mtl);

    CaveInfo info;
    info.triangles = faces;
    info.vertices = g.vertices();
    // Bounds of the undisplaced surface widened by the relief amplitude and the niche depths.
    double relief_max = 0.0;
    for (double amp = 0.018; amp > 1e-4; amp *= 0.5) relief_max += amp;
    info.extent[0][0] = -kHalfX - relief_max;
    info.extent[0][1] = -kHalfY - relief_max;
    info.extent[0][2] = -relief_max / 3.0;
    info.extent[1][0] = kHalfX + relief_max;
    info.extent[1][1] = kHalfY + relief_max;
    info.extent[1][2] = kWallHeight + kDomeRise + relief_max;
    for (const auto& n : surface.niches()) {
        info.niches.push_back(n.niche);
        // A niche carved into a wall pushes the surface outward beyond the plan.
        for (int a = 0; a < 2; ++a) {
            const double back = n.niche.center[a] - n.niche.normal[a] * n.niche.depth;
            info.extent[0][a] = std::min(info.extent[0][a], back - relief_max);
            info.extent[1][a] = std::max(info.extent[1][a], back + relief_max);
        }
    }

    nlohmann::json j;
    j["triangles"] = info.triangles;
    j["vertices"] = info.vertices;
    j["texcoords"] = vt_count;
    j["seed"] = options.seed;
    j["atlases"] = K;
    j["texture_size"] = options.texture_size;
    j["extent"] = {{info.extent[0][0], info.extent[0][1], info.extent[0][2]},
                   {info.extent[1][0], info.extent[1][1], info.extent[1][2]}};
    j["up"] = "z";
    j["units"] = "m";
    j["niches"] = nlohmann::json::array();
    for (const Niche& n : info.niches)
        j["niches"].push_back({{"center", {n.center[0], n.center[1], n.center[2]}},
                               {"normal", {n.normal[0], n.normal[1], n.normal[2]}},
                               {"width", n.width},
                               {"height", n.height},
                               {"depth", n.depth}});
    write_text_file(dir / "cave.json", j.dump(2) + "\n");
    std::filesystem::rename(dir / "cave.obj.tmp", dir / "cave.obj");
    if (options.context_capture_tiles >= 2) write_context_capture(dir, options.context_capture_tiles, options.context_capture_rows, K, options.brightness_jitter, options.seed);
    return info;
}

}  // namespace tessera
