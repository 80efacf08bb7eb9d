// tessera-build --mpi: rank 0 partitions, every rank builds subtrees that rank 0 hands out on
// request (largest first), rank 0 merges. Ranks share the work folder (a shared filesystem on a
// cluster). Waiting ranks poll with short sleeps instead of MPI's busy waits, so that a rank
// waiting for the partition or for the merge leaves its core to the ranks that work.
#include "tessera/builder/mpi.hpp"

#include <chrono>
#include <mutex>
#include <optional>
#include <stdexcept>
#include <string>
#include <thread>

#include <mpi.h>

#include "tessera/mesh.hpp"
#include "tessera/tileset.hpp"

namespace tessera {

namespace {

enum Tag : int { request_tag = 1, reply_tag = 2, done_tag = 3 };

void check(int rc, const char* what) {
    if (rc != MPI_SUCCESS) throw std::runtime_error(std::string("MPI: ") + what + " failed");
}

void wait_for(MPI_Request& request) {
    for (int done = 0;;) {
        check(MPI_Test(&request, &done, MPI_STATUS_IGNORE), "MPI_Test");
        if (done) return;
        std::this_thread::sleep_for(std::chrono::milliseconds(2));
    }
}

// Rank 0: hands out `order` one id at a time, to its own threads (take) and, from a thread of its
// own, to the other ranks' requests; ends once every other rank has said it is done.
class Dispatcher {
public:
    Dispatcher(std::vector<std::size_t> order, int ranks)
        : order_(std::move(order)), ranks_(ranks), handed_(std::size_t(ranks), 0) {}

    std::optional<std::size_t> take(int rank = 0) {
        std::lock_guard lock(mutex_);
        if (next_ >= order_.size()) return std::nullopt;
        ++handed_[std::size_t(rank)];
        return order_[next_++];
    }
    std::vector<int> handed() {
        std::lock_guard lock(mutex_);
        return handed_;
    }

    // Returns the number of ranks that reported a failure.
    int serve() {
        int done = 0, failed = 0;
        while (done < ranks_ - 1) {
            int flag = 0;
            MPI_Status status;
            check(MPI_Iprobe(MPI_ANY_SOURCE, MPI_ANY_TAG, MPI_COMM_WORLD, &flag, &status), "MPI_Iprobe");
            if (!flag) {
                std::this_thread::sleep_for(std::chrono::milliseconds(2));
                continue;
            }
            int message = 0;
            check(MPI_Recv(&message, 1, MPI_INT, status.MPI_SOURCE, status.MPI_TAG, MPI_COMM_WORLD, MPI_STATUS_IGNORE), "MPI_Recv");
            if (status.MPI_TAG == done_tag) {
                ++done;
                failed += message != 0;
                continue;
            }
            const std::optional<std::size_t> id = take(status.MPI_SOURCE);
            long long reply = id ? static_cast<long long>(*id) : -1;
            check(MPI_Send(&reply, 1, MPI_LONG_LONG, status.MPI_SOURCE, reply_tag, MPI_COMM_WORLD), "MPI_Send");
        }
        return failed;
    }

private:
    std::mutex mutex_;
    std::vector<std::size_t> order_;
    std::size_t next_ = 0;
    int ranks_;
    std::vector<int> handed_;  // subtrees handed to each rank
};

// Other ranks: one request at a time (their threads share it), answered by rank 0.
std::optional<std::size_t> request_subtree(std::mutex& mutex) {
    std::lock_guard lock(mutex);
    int ask = 0;
    long long reply = -1;
    MPI_Request request;
    check(MPI_Isend(&ask, 1, MPI_INT, 0, request_tag, MPI_COMM_WORLD, &request), "MPI_Isend");
    wait_for(request);
    check(MPI_Irecv(&reply, 1, MPI_LONG_LONG, 0, reply_tag, MPI_COMM_WORLD, &request), "MPI_Irecv");
    wait_for(request);
    if (reply < 0) return std::nullopt;
    return static_cast<std::size_t>(reply);
}

struct Finalize {
    ~Finalize() { MPI_Finalize(); }
};

}  // namespace

nlohmann::json build_with_mpi(const BuildOptions& options, std::filesystem::path work) {
    const auto start = std::chrono::steady_clock::now();
    int provided = 0;
    check(MPI_Init_thread(nullptr, nullptr, MPI_THREAD_SERIALIZED, &provided), "MPI_Init_thread");
    Finalize finalize;
    if (provided < MPI_THREAD_SERIALIZED)
        throw std::runtime_error("MPI: the library does not support MPI_THREAD_SERIALIZED (calls from one thread at a time)");
    int rank = 0, ranks = 1;
    MPI_Comm_rank(MPI_COMM_WORLD, &rank);
    MPI_Comm_size(MPI_COMM_WORLD, &ranks);
    if (options.output.empty()) throw InputError("--mpi: no output folder given (-o)");
    if (work.empty()) work = default_work_folder(options);
    BuildOptions own = options;
    own.quiet = options.quiet || rank != 0;  // one progress display

    // Stage 1, rank 0: the partition; its outcome (0, 1 failed, 2 bad input) goes to every rank.
    int outcome = 0;
    std::exception_ptr failure;
    if (rank == 0) {
        try {
            run_build_stage(own, {BuildStage::partition, work, {}, {}});
        } catch (const InputError&) {
            outcome = 2;
            failure = std::current_exception();
        } catch (...) {
            outcome = 1;
            failure = std::current_exception();
        }
    }
    MPI_Request request;
    check(MPI_Ibcast(&outcome, 1, MPI_INT, 0, MPI_COMM_WORLD, &request), "MPI_Ibcast");
    wait_for(request);
    if (failure) std::rethrow_exception(failure);
    if (outcome == 2) throw InputError("rank 0 could not partition the input (see its message)");
    if (outcome != 0) throw std::runtime_error("rank 0 could not partition the input (see its message)");

    // Stage 2, every rank: subtrees, dynamically balanced.
    BuildStage subtrees{BuildStage::subtrees, work, {}, {}};
    if (rank == 0) {
        Dispatcher dispatcher(subtrees_largest_first(read_manifest(work)), ranks);
        int failed_ranks = 0;
        std::thread server([&] {
            try {
                failed_ranks = dispatcher.serve();
            } catch (...) {
                failed_ranks = -1;
            }
        });
        subtrees.next = [&] { return dispatcher.take(); };
        try {
            run_build_stage(own, subtrees);
        } catch (...) {
            failure = std::current_exception();
            while (dispatcher.take()) {}  // the others stop asking
        }
        server.join();
        if (failure) std::rethrow_exception(failure);
        if (failed_ranks < 0) throw std::runtime_error("MPI: rank 0 lost contact with the other ranks");
        if (failed_ranks > 0) throw std::runtime_error(std::to_string(failed_ranks) + " rank(s) failed to build their subtrees (see their messages)");
        // Stage 3, rank 0: the top levels and tileset.json; the report gets the whole run's time.
        nlohmann::json report = run_build_stage(own, {BuildStage::merge, work, {}, {}});
        report["merge_wall_s"] = report["wall_s"];
        report["wall_s"] = std::chrono::duration<double>(std::chrono::steady_clock::now() - start).count();
        report["triangles_per_second"] = report["input"]["triangles"].get<double>() / report["wall_s"].get<double>();
        report["mpi"] = {{"ranks", ranks}, {"subtrees_per_rank", dispatcher.handed()}};
        write_file_atomic(std::filesystem::absolute(options.output) / "build-report.json", report.dump(2));
        return report;
    }
    std::mutex mutex;
    subtrees.next = [&] { return request_subtree(mutex); };
    int failed = 0;
    try {
        run_build_stage(own, subtrees);
    } catch (...) {
        failed = 1;
        failure = std::current_exception();
    }
    check(MPI_Isend(&failed, 1, MPI_INT, 0, done_tag, MPI_COMM_WORLD, &request), "MPI_Isend");
    wait_for(request);
    if (failure) std::rethrow_exception(failure);
    return nullptr;
}

}  // namespace tessera
