# The two quick-start commands: `make demo` and `make test` (see README.md).
.PHONY: setup demo test stop clean
setup:
	bash scripts/setup.sh

demo: setup
	bash scripts/demo.sh

test: setup
	cd build && ctest --output-on-failure --timeout 1200

stop:
	-kill $$(cat demo/serve.pid) 2>/dev/null; rm -f demo/serve.pid

clean:
	rm -rf build web/dist
