#pragma once
// A non-owning reference to a callable, for sinks called synchronously during a call (the stages'
// per-frame callbacks). Unlike std::function it never allocates: a lambda capturing more than two
// pointers would make std::function allocate on every frame. The callable must outlive the call that
// receives the FunctionRef. Trivially copyable; thread-bound like the callable it refers to.

#include <memory>
#include <type_traits>
#include <utility>

namespace ici {

template <typename Signature> class FunctionRef;

template <typename R, typename... Args> class FunctionRef<R(Args...)> {
public:
  template <typename F>
    requires(!std::is_same_v<std::remove_cvref_t<F>, FunctionRef> && std::is_invocable_r_v<R, F &, Args...>)
  FunctionRef(F &&f) noexcept // NOLINT(google-explicit-constructor): used like a function parameter
      : object_(const_cast<void *>(static_cast<const void *>(std::addressof(f)))),
        call_([](void *o, Args... args) -> R {
          return (*static_cast<std::remove_reference_t<F> *>(o))(std::forward<Args>(args)...);
        }) {}

  R operator()(Args... args) const { return call_(object_, std::forward<Args>(args)...); }

private:
  void *object_;
  R (*call_)(void *, Args...);
};

} // namespace ici
