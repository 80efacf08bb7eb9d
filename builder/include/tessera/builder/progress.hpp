// Progress of a stage on stderr with an ETA, and the resources each stage used.
#pragma once

#include <atomic>
#include <chrono>
#include <cstdint>
#include <mutex>
#include <string>

#include <nlohmann/json.hpp>

namespace tessera {

// `total` is in units of work, whose rate gives the ETA; with `items` (e.g. 85 "tiles") the line
// counts those and shows the work done as a percentage.
class Progress {
public:
    Progress(std::string stage, std::uint64_t total, bool quiet, std::uint64_t items = 0, std::string item_name = "");
    ~Progress();
    void advance(std::uint64_t work = 1, std::uint64_t items = 1);  // thread-safe

private:
    void print(std::uint64_t done, bool final);
    std::string stage_;
    std::uint64_t total_;
    bool quiet_;
    std::uint64_t items_total_;
    std::string item_name_;
    std::atomic<std::uint64_t> done_{0}, items_done_{0};
    std::chrono::steady_clock::time_point start_, last_print_;
    std::mutex print_mutex_;
};

// Wall time, CPU time (all threads) and peak resident memory of one stage.
class StageTimer {
public:
    explicit StageTimer(std::string name);
    nlohmann::json finish() const;  // {"name","wall_s","cpu_s","peak_rss_mb"}

private:
    std::string name_;
    std::chrono::steady_clock::time_point wall_start_;
    double cpu_start_;
};

double process_cpu_seconds();
double peak_rss_mb();  // VmHWM of this process

}  // namespace tessera
