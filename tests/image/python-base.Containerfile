# A Python base that behaves like the official python:3.11-slim for `pip` and `python`, made from a
# debootstrap'd Debian 12 (no registry needed): tests/image/image-test.sh builds it.
FROM localhost/thermopt-debian-base:bookworm
ENV DEBIAN_FRONTEND=noninteractive
# libgomp1: loaded by the Pinocchio wheels; in the base so an air-gapped runtime build needs no apt;
# libquadmath0 (x86): their Boost.
RUN apt-get update \
 && apt-get install -y --no-install-recommends python3 python3-venv ca-certificates libgomp1 \
      $(apt-cache show libquadmath0 >/dev/null 2>&1 && echo libquadmath0) \
 && apt-get clean \
 && rm -rf /var/lib/apt/lists/* /var/cache/apt/*.bin /usr/share/doc/* /usr/share/man/* /usr/share/locale/* \
 && python3 -m venv /opt/python \
 && /opt/python/bin/python -m pip --version
ENV PATH=/opt/python/bin:$PATH
CMD ["python3"]
