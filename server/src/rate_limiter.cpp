#include "tessera/server/rate_limiter.hpp"

#include <chrono>

namespace tessera::server {

double RateLimiter::take(const std::string& client) {
    const double now = std::chrono::duration<double>(std::chrono::steady_clock::now().time_since_epoch()).count();
    std::lock_guard lock(mutex_);
    if (buckets_.size() > 100'000)
        std::erase_if(buckets_, [&](const auto& kv) { return kv.second.tokens + (now - kv.second.at) * rate_ >= capacity_; });
    auto [it, fresh] = buckets_.try_emplace(client, Bucket{capacity_, now});
    auto& b = it->second;
    b.tokens = std::min(capacity_, b.tokens + (now - b.at) * rate_);
    b.at = now;
    if (b.tokens >= 1) {
        b.tokens -= 1;
        return 0;
    }
    return (1 - b.tokens) / rate_;
}

}  // namespace tessera::server
