# hrc: the two commands a newcomer needs are `make demo` and `make test`.
# Both create .venv with python3 and install what they need on first use.

PYTHON ?= python3
VENV   ?= .venv
BIN    := $(VENV)/bin
STAMP  := $(VENV)/.hrc-installed

.PHONY: demo test lint typecheck unit vectors bench models clean

$(STAMP): pyproject.toml
	$(PYTHON) -m venv $(VENV)
	$(BIN)/python -m pip install -q --upgrade pip
	$(BIN)/python -m pip install -q -e '.[dev]'
	touch $@

## demo: the whole system emulated end to end (no hardware, no network)
demo: $(STAMP)
	$(BIN)/hrc-robot demo

## test: lint, strict typing, golden vectors, then the test suite
test: lint typecheck vectors unit

lint: $(STAMP)
	$(BIN)/ruff check hrc tests

typecheck: $(STAMP)
	$(BIN)/mypy hrc

vectors: $(STAMP)
	$(BIN)/python -m hrc.wire.vectors --check protocol/vectors

unit: $(STAMP)
	$(BIN)/python -m pytest -q

## bench: the benchmarks whose figures docs/benchmarks.md quotes
bench: $(STAMP)
	$(BIN)/hrc-human bench framing --seconds 120 --json docs/bench-framing.json

## models: rebuild the bundled models (hrc/models) from synthetic demonstrations
models: $(STAMP)
	$(BIN)/hrc-robot build-models --out hrc/models --check

clean:
	rm -rf $(VENV) .mypy_cache .ruff_cache .pytest_cache .hypothesis

## install: both daemons as system services (as root; docs/operations.md). A venv in
## $(PREFIX) (its bin/ holds hrc-human and hrc-robot), the units, the glove's udev rule,
## the hrc user (sysusers.d), and the shipped configs in /etc/hrc unless already there.
## DESTDIR stages the files for a package instead (nothing is then started or reloaded).
PREFIX  ?= /opt/hrc
DESTDIR ?=
UNITDIR ?= /etc/systemd/system
.PHONY: install
install:
	test -x $(DESTDIR)$(PREFIX)/bin/python || $(PYTHON) -m venv $(DESTDIR)$(PREFIX)
	$(DESTDIR)$(PREFIX)/bin/python -m pip install -q --upgrade pip
	$(DESTDIR)$(PREFIX)/bin/python -m pip install -q .
	install -d $(DESTDIR)$(UNITDIR)/hrc-human.service.d $(DESTDIR)/etc/udev/rules.d \
		$(DESTDIR)/usr/lib/sysusers.d $(DESTDIR)/etc/hrc $(DESTDIR)$(PREFIX)/share/doc
	install -m 0644 systemd/hrc-human.service systemd/hrc-robot.service \
		systemd/hrc-rfcomm.service $(DESTDIR)$(UNITDIR)/
	install -m 0644 systemd/hrc-human.service.d/10-glove-device.conf \
		$(DESTDIR)$(UNITDIR)/hrc-human.service.d/
	install -m 0644 systemd/99-hrc-glove.rules $(DESTDIR)/etc/udev/rules.d/
	install -m 0644 systemd/hrc.sysusers.conf $(DESTDIR)/usr/lib/sysusers.d/hrc.conf
	for f in daemons/human.toml daemons/robot.toml systemd/glove.env; do \
		dest=$(DESTDIR)/etc/hrc/$$(basename $$f); \
		test -e $$dest || install -m 0644 $$f $$dest; \
	done
	install -m 0644 docs/*.md $(DESTDIR)$(PREFIX)/share/doc/
	if [ -z "$(DESTDIR)" ]; then \
		systemd-sysusers hrc.conf 2>/dev/null || systemd-sysusers; \
		systemctl daemon-reload; \
		udevadm control --reload && udevadm trigger --subsystem-match=tty || true; \
		echo "installed: edit /etc/hrc/*.toml, check with hrc-robot/hrc-human check-config and doctor,"; \
		echo "then: systemctl enable --now hrc-robot (robot PC) or hrc-human (glove PC)"; \
	fi
	@$(MAKE) --no-print-directory install-key

## install-key: the MAC key both shipped configs name ([security] key_file), mode 0600
## and owned by the daemons' user; an existing key is never touched. Staged with
## DESTDIR (a package), no key is made (each site needs its own secret): the exact
## command is printed instead. Both hosts need the same key: copy it over (docs/security.md).
HRC_KEY  ?= /etc/hrc/hrc.key
HRC_USER ?= hrc
KEYGEN   ?= $(PREFIX)/bin/hrc-robot keygen
.PHONY: install-key
install-key:
	@if [ -n "$(DESTDIR)" ]; then \
		echo "no key staged: on the target host, as root, run:"; \
		echo "  $(KEYGEN) -o $(HRC_KEY) && chown $(HRC_USER): $(HRC_KEY)"; \
		echo "(on one host; then copy $(HRC_KEY) to the other over a secure channel)"; \
	elif [ -e "$(HRC_KEY)" ] || [ -L "$(HRC_KEY)" ]; then \
		echo "$(HRC_KEY): exists, kept (never overwritten)"; \
	else \
		$(KEYGEN) -o $(HRC_KEY) || { \
			echo "could not create $(HRC_KEY); run: $(KEYGEN) -o $(HRC_KEY) && chown $(HRC_USER): $(HRC_KEY)"; \
			exit 1; }; \
		chown $(HRC_USER): $(HRC_KEY) || { \
			echo "$(HRC_KEY) is not the daemons' yet; run: chown $(HRC_USER): $(HRC_KEY)"; \
			exit 1; }; \
	fi
