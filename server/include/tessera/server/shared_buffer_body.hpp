#pragma once
// A Beast body that sends bytes [offset, offset + length) of a shared, immutable buffer: files
// from the in-memory cache go out in one write with their headers, with no copy per request.
#include <boost/asio/buffer.hpp>
#include <boost/beast/core/error.hpp>
#include <boost/beast/http/message.hpp>
#include <boost/optional.hpp>

#include <cstdint>
#include <memory>
#include <string>
#include <utility>

namespace tessera::server {

struct SharedBufferBody {
    struct value_type {
        std::shared_ptr<const std::string> data;
        std::size_t offset = 0;
        std::size_t length = 0;
    };

    static std::uint64_t size(const value_type& body) { return body.length; }

    class writer {
    public:
        using const_buffers_type = boost::asio::const_buffer;

        template <bool isRequest, class Fields>
        writer(boost::beast::http::header<isRequest, Fields>&, const value_type& body) : body_(body) {}

        void init(boost::beast::error_code& ec) { ec = {}; }

        boost::optional<std::pair<const_buffers_type, bool>> get(boost::beast::error_code& ec) {
            ec = {};
            if (sent_ || body_.length == 0) return boost::none;
            sent_ = true;
            return {{const_buffers_type(body_.data->data() + body_.offset, body_.length), false}};
        }

    private:
        const value_type& body_;
        bool sent_ = false;
    };
};

}  // namespace tessera::server
