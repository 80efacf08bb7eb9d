#include "tessera/server/work_deadline.hpp"

namespace tessera::server {
namespace {

thread_local std::chrono::steady_clock::time_point deadline = std::chrono::steady_clock::time_point::max();

}  // namespace

WorkDeadline::WorkDeadline(std::chrono::steady_clock::duration budget) : previous_(deadline) {
    deadline = std::min(previous_, std::chrono::steady_clock::now() + budget);
}

WorkDeadline::~WorkDeadline() { deadline = previous_; }

void check_work_deadline() {
    if (deadline != std::chrono::steady_clock::time_point::max() && std::chrono::steady_clock::now() > deadline)
        throw WorkTimeout("the request worked longer than --work-timeout allows");
}

}  // namespace tessera::server
