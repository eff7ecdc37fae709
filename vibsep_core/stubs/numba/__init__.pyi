# The part of numba's interface the core uses. numba ships no types: without this stub every
# compiled kernel would be Any to its callers. A dispatcher is called like the function it
# compiled, so njit keeps the function's signature.
from collections.abc import Callable
from typing import Any, Literal, TypeVar, overload

_F = TypeVar("_F", bound=Callable[..., Any])

@overload
def njit(function: _F, /) -> _F: ...
@overload
def njit(
    *,
    cache: bool = ...,
    fastmath: bool = ...,
    inline: Literal["never", "always"] = ...,
    parallel: bool = ...,
    nogil: bool = ...,
    boundscheck: bool = ...,
    error_model: Literal["python", "numpy"] = ...,
) -> Callable[[_F], _F]: ...
