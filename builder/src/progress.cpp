#include "tessera/builder/progress.hpp"

#include <algorithm>
#include <cstdio>
#include <fstream>
#include <sys/resource.h>
#include <unistd.h>

namespace tessera {

Progress::Progress(std::string stage, std::uint64_t total, bool quiet, std::uint64_t items, std::string item_name)
    : stage_(std::move(stage)), total_(total), quiet_(quiet), items_total_(items), item_name_(std::move(item_name)),
      start_(std::chrono::steady_clock::now()), last_print_(start_) {}

Progress::~Progress() { print(done_.load(), true); }

void Progress::advance(std::uint64_t work, std::uint64_t items) {
    std::uint64_t now_done = done_.fetch_add(work) + work;
    items_done_ += items;
    auto now = std::chrono::steady_clock::now();
    // A terminal gets a live line; a log file gets a line every 5 s.
    const auto interval = isatty(STDERR_FILENO) ? std::chrono::milliseconds(250) : std::chrono::milliseconds(5000);
    std::unique_lock lock(print_mutex_, std::try_to_lock);
    if (!lock.owns_lock() || now - last_print_ < interval) return;
    last_print_ = now;
    print(now_done, false);
}

void Progress::print(std::uint64_t done, bool final) {
    if (quiet_) return;
    const double elapsed = std::chrono::duration<double>(std::chrono::steady_clock::now() - start_).count();
    // Work estimates can run past their total: the line never shows more than all of it.
    const double fraction = total_ ? std::min(1.0, double(done) / double(total_)) : 1.0;
    char count[96];
    if (items_total_)
        std::snprintf(count, sizeof count, "%llu/%llu %s", (unsigned long long)items_done_.load(),
                      (unsigned long long)items_total_, item_name_.c_str());
    else
        std::snprintf(count, sizeof count, "%llu/%llu", (unsigned long long)std::min(done, total_), (unsigned long long)total_);
    char line[256];
    if (final)
        std::snprintf(line, sizeof line, "[%s] %s done in %.1f s", stage_.c_str(), count, elapsed);
    else {
        const double eta = fraction > 0 ? elapsed * (1 - fraction) / fraction : 0;
        std::snprintf(line, sizeof line, "[%s] %s (%.0f%%%s) elapsed %.1f s, ETA %.1f s", stage_.c_str(), count, 100 * fraction,
                      items_total_ ? " of the work" : "", elapsed, eta);
    }
    std::fprintf(stderr, isatty(STDERR_FILENO) ? "\r%-78s%s" : "%s%s", line, final || !isatty(STDERR_FILENO) ? "\n" : "");
    std::fflush(stderr);
}

double process_cpu_seconds() {
    rusage usage{};
    getrusage(RUSAGE_SELF, &usage);
    return double(usage.ru_utime.tv_sec + usage.ru_stime.tv_sec) + 1e-6 * double(usage.ru_utime.tv_usec + usage.ru_stime.tv_usec);
}

double peak_rss_mb() {
    std::ifstream status("/proc/self/status");
    std::string key;
    while (status >> key) {
        if (key == "VmHWM:") {
            double kb = 0;
            status >> kb;
            return kb / 1024.0;
        }
        std::getline(status, key);
    }
    return 0;
}

StageTimer::StageTimer(std::string name)
    : name_(std::move(name)), wall_start_(std::chrono::steady_clock::now()), cpu_start_(process_cpu_seconds()) {}

nlohmann::json StageTimer::finish() const {
    return {{"name", name_},
            {"wall_s", std::chrono::duration<double>(std::chrono::steady_clock::now() - wall_start_).count()},
            {"cpu_s", process_cpu_seconds() - cpu_start_},
            {"peak_rss_mb", peak_rss_mb()}};
}

}  // namespace tessera
