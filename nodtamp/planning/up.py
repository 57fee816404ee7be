"""The unified-planning bridge: a ``SymbolicDomain`` as unified-planning objects (:class:`UPDomain`).

Every operator (see ``nodtamp.planning.emit``) becomes an ``InstantaneousAction``: a hand-object one
needs ``(handempty)``, adds ``(holding ?obj ?g)`` and deletes ``(handempty)``; an object-object one
needs ``(holding ?held ?g)``, adds its relation, deletes the holding and adds ``(handempty)``. The grasp
parameter is restricted to the operator's symbols by one disjunction of equalities (left out when they
are every symbol of the grasp type), the hand-written extra conditions are parsed from ``symbolic.json``
(errors carry its file and line) and ``(not (blocked-<operator> ...))`` lets a skeleton generator forbid
a grounded action. ``domain_pddl`` writes the domain with unified-planning's ``PDDLWriter``.

unified-planning is imported inside the methods, so importing this module stays light.
"""

from __future__ import annotations

import warnings
from collections import OrderedDict
from collections.abc import Mapping
from typing import Any

from nodtamp.errors import PDDLError
from nodtamp.planning.domain import HAND_EMPTY, HOLDING, Operator, SymbolicDomain
from nodtamp.planning.domain_spec import SPEC_FILE, ExtraPrecondition
from nodtamp.planning.sexpr import SExpr, SList, Sym, read_sexprs, typed_list
from nodtamp.skills.modes import HAND_OBJECT

__all__ = ["UPDomain", "domain_pddl"]


class UPDomain:
    """A ``SymbolicDomain`` as unified-planning objects, in its own ``Environment`` (credits silenced,
    objects may share a name with a type, as ``cabinet - cabinet`` does).

    Attributes: env, types (name -> UserType), fluents (name -> Fluent), constants (symbol -> Object),
    actions (operator name -> InstantaneousAction).
    """

    def __init__(self, domain: SymbolicDomain, env: Any = None):
        from unified_planning.environment import Environment
        from unified_planning.model import Fluent, InstantaneousAction, Object

        self.domain = domain
        if env is None:
            env = Environment()
            env.credits_stream = None
            env.error_used_name = False
        self.env = env
        tm = env.type_manager
        self.types: dict[str, Any] = {}
        for t, parent in domain.types:
            self.types[t] = tm.UserType(t, None if parent == "object" else self.types[parent])
        self.fluents: dict[str, Any] = {}
        for name, sig in domain.predicates:
            self.fluents[name] = Fluent(
                name, tm.BoolType(), _signature=OrderedDict((p, self.types[t]) for p, t in sig), environment=env
            )
        self.constants: dict[str, Any] = {}
        for s in domain.symbols:
            if s.pddl_type:
                self.constants[s.name] = Object(s.name, self.types[s.pddl_type], env)
        em = env.expression_manager
        self.actions: dict[str, Any] = {}
        for op in domain.operators:
            a = InstantaneousAction(
                op.name, _parameters=OrderedDict((p, self.types[t]) for p, t in op.parameters), _env=env
            )
            params = a.parameters
            objs, g = params[:-1], params[-1]
            scope = dict(zip(op.roles, objs, strict=True))
            scope["g"] = g
            f = self.fluents
            if op.mode == HAND_OBJECT:
                a.add_precondition(f[HAND_EMPTY]())
            else:
                a.add_precondition(f[HOLDING](objs[0], g))
            all_of_type = [s.name for s in domain.symbols if s.pddl_type == op.grasp_type]
            if set(op.grasp_symbols) != set(all_of_type):
                a.add_precondition(em.Or(*[em.Equals(g, self.constants[s]) for s in op.grasp_symbols]))
            for text, extra in zip(op.conditions, self._extras_for(op), strict=True):
                a.add_precondition(self.condition_from_text(text, scope, extra))
            a.add_precondition(em.Not(f[op.blocked_predicate](*params)))
            if op.mode == HAND_OBJECT:
                a.add_effect(f[HOLDING](objs[0], g), True)
                a.add_effect(f[HAND_EMPTY](), False)
            else:
                a.add_effect(f[op.relation](objs[0], objs[1]), True)
                a.add_effect(f[HOLDING](objs[0], g), False)
                a.add_effect(f[HAND_EMPTY](), True)
            self.actions[op.name] = a

    def _extras_for(self, op: Operator) -> list[ExtraPrecondition]:
        roles = dict(zip(op.roles, op.categories, strict=True))
        return [e for e in self.domain.spec.preconditions if e.matches(op.skill, roles)]

    # ------------------------------------------------------------------------------------------ problems

    def new_problem(self, name: str = "problem") -> Any:
        """A unified-planning ``Problem`` holding the domain (fluents default false, actions, constants)."""
        from unified_planning.model import Problem

        p = Problem(name, self.env)
        for fl in self.fluents.values():
            p.add_fluent(fl, default_initial_value=False)
        p.add_actions(list(self.actions.values()))
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", UserWarning)  # objects named like their type
            p.add_objects(list(self.constants.values()))
        return p

    def domain_pddl(self) -> str:
        """The domain written by unified-planning's ``PDDLWriter`` (deterministic: constants in symbol
        order, every grasp symbol a constant)."""
        from unified_planning.io import PDDLWriter

        problem = self.new_problem(self.domain.name)
        w = PDDLWriter(problem)
        consts: dict[Any, list[Any]] = {}
        for o in self.constants.values():
            consts.setdefault(o.type, []).append(o)
        w.domain_objects = consts  # the writer keeps sets (hash order); give it ordered lists
        return w.get_domain()

    # ------------------------------------------------------------------------------------------ conditions

    def condition_from_text(self, text: str, scope: Mapping[str, Any], extra: ExtraPrecondition | None = None) -> Any:
        path = self.domain.spec.path or SPEC_FILE
        offset = (extra.line - 1) if extra is not None and extra.line else 0
        exprs = read_sexprs(text, path, line_offset=offset)
        if len(exprs) != 1:
            raise PDDLError(path, extra.line if extra else None, text, "a condition must be one expression")
        return self.condition(exprs[0], dict(scope), self.constants, path)

    def condition(self, e: SExpr, scope: dict[str, Any], objects: Mapping[str, Any], path: str) -> Any:
        """A UP boolean expression from a PDDL condition (and, or, not, imply, exists, forall, =, atoms).
        ``scope``: variable name (without ``?``) -> UP Parameter/Variable; ``objects``: name -> Object."""
        from unified_planning.model import Variable

        em = self.env.expression_manager
        if isinstance(e, Sym):
            raise PDDLError(path, e.line, e.text, "expected a parenthesised condition")
        head = e.head()
        args = e.items[1:]
        if head is None:
            raise PDDLError(path, e.line, "(", "expected a predicate or connective after '('")
        if head == "and":
            return em.And(*[self.condition(a, scope, objects, path) for a in args]) if args else em.TRUE()
        if head == "or":
            return em.Or(*[self.condition(a, scope, objects, path) for a in args]) if args else em.FALSE()
        if head in ("not", "imply"):
            want = 1 if head == "not" else 2
            if len(args) != want:
                raise PDDLError(path, e.line, head, f"'{head}' takes {want} argument(s), got {len(args)}")
            parts = [self.condition(a, scope, objects, path) for a in args]
            return em.Not(parts[0]) if head == "not" else em.Implies(*parts)
        if head in ("exists", "forall"):
            if len(args) != 2 or not isinstance(args[0], SList):
                raise PDDLError(path, e.line, head, f"'{head}' takes a variable list and a condition")
            inner = dict(scope)
            variables = []
            for name, tname, line in typed_list(args[0].items, path, var=True):
                if tname not in self.types:
                    raise PDDLError(path, line, tname, f"unknown type; valid types: {', '.join(sorted(self.types))}")
                v = Variable(name, self.types[tname], self.env)
                inner[name] = v
                variables.append(v)
            body = self.condition(args[1], inner, objects, path)
            return em.Exists(body, *variables) if head == "exists" else em.Forall(body, *variables)
        terms = [self._term(a, scope, objects, path) for a in args]
        if head == "=":
            if len(terms) != 2:
                raise PDDLError(path, e.line, "=", f"'=' takes 2 arguments, got {len(terms)}")
            return em.Equals(terms[0], terms[1])
        if head not in self.fluents:
            raise PDDLError(
                path, e.items[0].line, head, f"unknown predicate; valid predicates: {', '.join(self.fluents)}"
            )
        fl = self.fluents[head]
        if len(terms) != fl.arity:
            raise PDDLError(
                path, e.items[0].line, head, f"predicate {head!r} takes {fl.arity} argument(s), got {len(terms)}"
            )
        for a, t, p in zip(args, terms, fl.signature, strict=True):
            if not p.type.is_compatible(t.type):
                raise PDDLError(path, a.line, str(a), f"argument of type {t.type} where {head!r} expects {p.type}")
        return fl(*terms)

    def _term(self, a: SExpr, scope: Mapping[str, Any], objects: Mapping[str, Any], path: str) -> Any:
        em = self.env.expression_manager
        if not isinstance(a, Sym):
            raise PDDLError(path, a.line, a.first_token(), "expected an object or variable, not a list")
        if a.text.startswith("?"):
            v = scope.get(a.text[1:])
            if v is None:
                raise PDDLError(
                    path, a.line, a.text, f"unbound variable; in scope: {', '.join('?' + k for k in scope)}"
                )
            return em.auto_promote(v)[0]
        o = objects.get(a.text)
        if o is None:
            raise PDDLError(path, a.line, a.text, f"unknown object; valid objects: {', '.join(sorted(objects))}")
        return em.ObjectExp(o)


def domain_pddl(domain: SymbolicDomain) -> str:
    """``domain.pddl`` text of ``domain`` (unified-planning ``PDDLWriter``, constants in symbol order)."""
    return UPDomain(domain).domain_pddl()
