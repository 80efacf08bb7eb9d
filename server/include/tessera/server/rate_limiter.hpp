#pragma once
// The API's request rates per client (--rate-read, --rate-write).
#include <algorithm>
#include <mutex>
#include <string>
#include <unordered_map>

namespace tessera::server {

// Token buckets keyed by client (the caller's name for it: the user of a known token, else the
// address): `rate` requests per second, bursts of up to max(rate, 1). Idle full buckets are
// dropped when the table grows large.
class RateLimiter {
public:
    explicit RateLimiter(double rate) : rate_(rate), capacity_(std::max(rate, 1.0)) {}
    bool enabled() const { return rate_ > 0; }
    // 0 if the request may go ahead, else the seconds until it could (for Retry-After).
    double take(const std::string& client);

private:
    struct Bucket {
        double tokens;
        double at;  // seconds on the steady clock
    };
    const double rate_, capacity_;
    std::mutex mutex_;
    std::unordered_map<std::string, Bucket> buckets_;
};

}  // namespace tessera::server
