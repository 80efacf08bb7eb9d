#pragma once
// The time one request may work on a worker thread (--work-timeout). A WorkDeadline marks it for
// the thread while it lives; loops whose work grows with the input call check_work_deadline(),
// which throws WorkTimeout once it has passed. Without a WorkDeadline, nothing is checked.
#include <chrono>
#include <stdexcept>

namespace tessera::server {

struct WorkTimeout : std::runtime_error {
    using std::runtime_error::runtime_error;
};

class WorkDeadline {
public:
    explicit WorkDeadline(std::chrono::steady_clock::duration budget);
    ~WorkDeadline();
    WorkDeadline(const WorkDeadline&) = delete;
    WorkDeadline& operator=(const WorkDeadline&) = delete;

private:
    std::chrono::steady_clock::time_point previous_;
};

void check_work_deadline();

}  // namespace tessera::server
