"""ttbot: the integration layer (messages, Zenoh transport, nodes, command line).

`ttbot.errors`, `ttbot.config`, `ttbot.arrays` and `ttbot.hermite` are
dependency-free leaf modules: the one exception base, the one config
mechanism, the read-only array copy and the cubic Hermite curve that every
package of the project shares. Nothing else of `ttbot` is imported by the
domain packages.
"""

__version__ = "0.1.0"
