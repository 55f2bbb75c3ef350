.PHONY: test install-test-deps demo proto

# The README's test command: install what the tests need, then run all of them.
test: install-test-deps
	./scripts/run-tests.sh

install-test-deps:
	./scripts/install-test-deps.sh

demo:
	python3 -m pip install -q . && locar demo

proto:
	python3 scripts/gen_proto.py
