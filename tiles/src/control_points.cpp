// Control points: a CSV of model and surveyed coordinates → 7-parameter similarity (Umeyama).
#include <cmath>
#include <fstream>
#include <sstream>

#include <Eigen/Geometry>
#include <Eigen/SVD>

#include "tessera/georeference.hpp"
#include "tessera/mesh.hpp"

namespace tessera {

namespace {

std::string trim(std::string s) {
    const char* ws = " \t\r\n\"";
    s.erase(0, s.find_first_not_of(ws));
    s.erase(s.find_last_not_of(ws) + 1);
    return s;
}

std::vector<std::string> split_csv(const std::string& line) {
    std::vector<std::string> fields;
    std::stringstream ss(line);
    std::string field;
    while (std::getline(ss, field, ',')) fields.push_back(trim(field));
    if (!line.empty() && line.back() == ',') fields.emplace_back();
    return fields;
}

}  // namespace

std::vector<ControlPoint> read_control_points(const std::filesystem::path& file) {
    std::ifstream in(file);
    if (!in) throw InputError(file.string() + ": cannot open control points");
    const char* expected = "expected 7 comma-separated columns: name,x,y,z,X,Y,Z (model x,y,z; surveyed X,Y,Z)";
    std::vector<ControlPoint> points;
    std::string line;
    bool header = true;
    for (int number = 1; std::getline(in, line); ++number) {
        const std::string text = trim(line);
        if (text.empty() || text[0] == '#') continue;
        const std::string where = file.string() + ":" + std::to_string(number);
        auto fields = split_csv(text);
        if (fields.size() != 7) throw InputError(where + ": " + expected + ", got " + std::to_string(fields.size()));
        if (header) {  // the first row names the columns
            header = false;
            continue;
        }
        ControlPoint p;
        p.name = fields[0];
        p.line = number;
        if (p.name.empty()) throw InputError(where + ": the point has no name");
        for (int i = 0; i < 6; ++i) {
            const std::string& f = fields[std::size_t(i + 1)];
            std::size_t used = 0;
            double v = 0;
            try {
                v = std::stod(f, &used);
            } catch (const std::exception&) {
                used = 0;
            }
            if (used == 0 || used != f.size() || !std::isfinite(v))
                throw InputError(where + ": column " + std::to_string(i + 2) + " '" + f + "' is not a number");
            (i < 3 ? p.model : p.surveyed)[i % 3] = v;
        }
        points.push_back(std::move(p));
    }
    if (header) throw InputError(file.string() + ": empty; " + expected + " with a header row");
    return points;
}

namespace {

Similarity umeyama_fit(const std::vector<ControlPoint>& points, std::size_t skip) {
    const Eigen::Index n = Eigen::Index(points.size() - (skip < points.size() ? 1 : 0));
    Eigen::Matrix3Xd src(3, n), dst(3, n);
    for (std::size_t i = 0, c = 0; i < points.size(); ++i) {
        if (i == skip) continue;
        src.col(Eigen::Index(c)) = points[i].model;
        dst.col(Eigen::Index(c++)) = points[i].surveyed;
    }
    // Centre both sides first: surveyed coordinates are often millions of metres.
    const Eigen::Vector3d src_mean = src.rowwise().mean(), dst_mean = dst.rowwise().mean();
    src.colwise() -= src_mean;
    dst.colwise() -= dst_mean;
    Eigen::JacobiSVD<Eigen::Matrix3Xd> svd(src);
    const auto sv = svd.singularValues();
    if (!(sv[0] > 0) || sv[1] < 1e-6 * sv[0])
        throw InputError("control points: the model points all lie on one line (or coincide); "
                         "a similarity needs at least 3 points not on one line");
    const Eigen::Matrix4d m = Eigen::umeyama(src, dst, true);
    Similarity t;
    const Eigen::Matrix3d sr = m.topLeftCorner<3, 3>();
    t.scale = std::cbrt(sr.determinant());
    t.rotation = sr / t.scale;
    t.translation = dst_mean + m.block<3, 1>(0, 3) - sr * src_mean;
    return t;
}

}  // namespace

SimilarityFit fit_similarity(const std::vector<ControlPoint>& points) {
    if (points.size() < 3)
        throw InputError("control points: need at least 3 points for a similarity transform, got " +
                         std::to_string(points.size()));
    SimilarityFit fit;
    fit.transform = umeyama_fit(points, points.size());
    double sum = 0;
    for (const auto& p : points) {
        Eigen::Vector3d r = p.surveyed - fit.transform.apply(p.model);
        fit.residuals.push_back(r);
        sum += r.squaredNorm();
        fit.max = std::max(fit.max, r.norm());
    }
    fit.rmse = std::sqrt(sum / double(points.size()));
    if (points.size() >= 4)
        for (std::size_t i = 0; i < points.size(); ++i) {
            try {
                fit.leave_one_out.push_back((points[i].surveyed - umeyama_fit(points, i).apply(points[i].model)).norm());
            } catch (const InputError&) {  // the others alone are on one line
                fit.leave_one_out.push_back(-1);
            }
        }
    return fit;
}

nlohmann::json report_control_points(const std::vector<ControlPoint>& points, const SimilarityFit& fit,
                                     double threshold, std::FILE* log) {
    const auto& t = fit.transform;
    nlohmann::json rows = nlohmann::json::array();
    std::size_t flagged = 0;
    if (log)
        std::fprintf(log, "control points: %-16s %10s %10s %10s %10s %10s\n", "name", "dx", "dy", "dz", "|d| m", "others m");
    for (std::size_t i = 0; i < points.size(); ++i) {
        const Eigen::Vector3d& r = fit.residuals[i];
        const bool beyond = r.norm() > threshold;
        flagged += beyond;
        rows.push_back({{"name", points[i].name}, {"line", points[i].line},
                        {"residual", {r[0], r[1], r[2]}}, {"distance", r.norm()}, {"flagged", beyond}});
        if (i < fit.leave_one_out.size()) rows.back()["leave_one_out"] = fit.leave_one_out[i];
        if (log)
            std::fprintf(log, "control points: %-16s %10.4f %10.4f %10.4f %10.4f %10.4f%s\n", points[i].name.c_str(), r[0],
                         r[1], r[2], r.norm(), i < fit.leave_one_out.size() ? fit.leave_one_out[i] : -1.0,
                         beyond ? "  BEYOND THRESHOLD" : "");
    }
    if (log)
        std::fprintf(log, "control points: %zu points, scale %.9f, RMSE %.4f m, max %.4f m, %zu beyond %.4f m\n",
                     points.size(), t.scale, fit.rmse, fit.max, flagged, threshold);
    nlohmann::json rotation = nlohmann::json::array();
    for (int r = 0; r < 3; ++r) rotation.push_back({t.rotation(r, 0), t.rotation(r, 1), t.rotation(r, 2)});
    return {{"points", rows}, {"count", points.size()}, {"rmse", fit.rmse}, {"max", fit.max},
            {"threshold", threshold}, {"flagged", flagged}, {"scale", t.scale}, {"rotation", rotation},
            {"translation", {t.translation[0], t.translation[1], t.translation[2]}}};
}

}  // namespace tessera
