# Live mutants of ballplate_common.domains that no test should kill, each with its reason
# (tools/mutation.py; docs/testing.md, "Mutation testing").
equivalent:
  ballplate_common.domains.xǁDomainLeaseǁclaim__mutmut_3: >-
    range(103) for range(101): the two extra tries come after every domain was tried
    once and try two of them again, already found held; the answer is the same error
  ballplate_common.domains.xǁDomainLeaseǁclaim__mutmut_4: >-
    range(102) for range(101): one extra try, of a domain already found held
